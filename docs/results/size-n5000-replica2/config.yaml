# The size study's two cases at N = 5000 (config/size.yaml) with 8 new packings each:
# seeds 201-208 instead of 1-6 (a second set of new packings, beside seeds 101-108 of
# docs/results/size-n5000-replica).  Given after config/size.yaml, it replaces its grid and
# its extra-points table:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size.yaml \
#       docs/results/size-n5000-replica2/config.yaml
sweep:
  n_atoms: [5000]
  k_n: [2000.0]                          # lj pressure: the soft case, phi = 0.647
  phi: [0.647]
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]
  seeds: [201, 202, 203, 204, 205, 206, 207, 208]
  n_seeds: 0
extra_points: docs/results/size-n5000-replica2/stiff_points.tsv
