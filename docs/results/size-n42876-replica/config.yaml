# The soft case of the size study (config/size.yaml: k_n = 2000 lj pressure, phi = 0.647) at the
# paper's size, N = 42876, with 4 new packings: seeds 101-104 (the size study has seeds 1-8 of
# this case).  The soft case alone, because it is where the rules were weakest at this size
# (docs/error-model.md); 4 seeds, because one soft packing at this size costs about
# 0.7 core-hours.  Given after config/size.yaml, it replaces its grid and its extra points:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size.yaml \
#       docs/results/size-n42876-replica/config.yaml
sweep:
  n_atoms: [42876]
  k_n: [2000.0]                          # lj pressure
  phi: [0.647]                           # dimensionless
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]                   # dimensionless (FIRE does not use it; it is a coordinate)
  seeds: [101, 102, 103, 104]
  n_seeds: 0
extra_points: ""
resources:
  pack_runtime: 600                      # minutes, as config/size-full.yaml
  inflate_runtime: 300                   # minutes
