# The stiff case of the size study (config/size_points.tsv: k_n = 2e5 lj pressure, phi = 0.70) at
# the paper's size, N = 42876, with 8 new packings: seeds 101-108 (the size study has seeds 1-8
# of this case).  The companion of size-n42876-replica (the soft case's new packings), so that
# both cases of the size study are measured on packings the rules never saw at this size.  Given
# after config/size.yaml, it replaces its grid and its extra points:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size.yaml \
#       docs/results/size-n42876-stiff-replica/config.yaml
sweep:
  n_atoms: [42876]
  k_n: [200000.0]                        # lj pressure
  phi: [0.70]                            # dimensionless
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]                   # dimensionless (FIRE does not use it; it is a coordinate)
  seeds: [101, 102, 103, 104, 105, 106, 107, 108]
  n_seeds: 0
extra_points: ""
resources:
  pack_runtime: 600                      # minutes, as config/size-full.yaml
  inflate_runtime: 300                   # minutes
