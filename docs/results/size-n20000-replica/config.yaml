# The size study's two cases at N = 20000 (config/size.yaml) with 8 new packings each:
# seeds 101-108 instead of 1-4.  Given after config/size.yaml, it replaces its grid and its
# extra-points table:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size.yaml \
#       docs/results/size-n20000-replica/config.yaml
sweep:
  n_atoms: [20000]
  k_n: [2000.0]                          # lj pressure: the soft case, phi = 0.647
  phi: [0.647]
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]
  seeds: [101, 102, 103, 104, 105, 106, 107, 108]
  n_seeds: 0
extra_points: docs/results/size-n20000-replica/stiff_points.tsv
