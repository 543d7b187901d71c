# The soft case of the size study (config/size.yaml: k_n = 2000 lj pressure, phi = 0.647) at the
# paper's size, N = 42876, with 8 new packings: seeds 101-108 (the size study has seeds 1-8 of
# this case).  The soft case alone, because it is where the rules were weakest at this size
# (docs/error-model.md).  Seeds 101-104 were run first (one soft packing at this size costs
# about 0.7 core-hours); seeds 105-108 were added, before they ran, because 4 seeds give too
# few seed-scatter nulls (3 independent deviations per point), whatever their result.  Given after config/size.yaml, it replaces its grid and its extra points:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size.yaml \
#       docs/results/size-n42876-replica/config.yaml
sweep:
  n_atoms: [42876]
  k_n: [2000.0]                          # lj pressure
  phi: [0.647]                           # dimensionless
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]                   # dimensionless (FIRE does not use it; it is a coordinate)
  seeds: [101, 102, 103, 104, 105, 106, 107, 108]
  n_seeds: 0
extra_points: ""
resources:
  pack_runtime: 600                      # minutes, as config/size-full.yaml
  inflate_runtime: 300                   # minutes
