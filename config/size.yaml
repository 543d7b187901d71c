# Size study of issue 11: does the anomaly survive size?  See docs/size-scaling.md.
# Two cases, each at N = 2000, 5000, 10000, 20000 (the grid below is the soft case at
# N = 2000; every other run is a row of config/size_points.tsv):
#   soft:  k_n = 2000 lj pressure, phi = 0.647 (the paper's soft case), +10 and +30 %
#   stiff: k_n = 2e5 lj pressure,  phi = 0.70,  +10 and +30 %
# Fixed phi, not fixed P/k_n: the wall radius follows from phi, and the workflow has no
# pressure control; the measured P/k_n of every N is in docs/size-scaling.md.
# Seeds: 8 at N = 2000, 6 at 5000, 4 at 10000, 6 at 20000 (from the cost table in
# docs/size-scaling.md).  Run one size (targets go before --configfile):
#   .venv/bin/snakemake --profile profiles/local \
#       $(.venv/bin/kappamap runs --configfile config/size.yaml --match n_atoms~2000/) \
#       --configfile config/size.yaml
# Add N = 42876 (5 seeds of the soft case, 8 of the stiff) with a second config file:
#   --configfile config/size.yaml config/size-full.yaml
# Numbers in YAML: write 2.0e+5 or 200000 (PyYAML reads "2e5" as a string).
sweep:
  n_atoms: [2000]
  k_n: [2000.0]                          # lj pressure
  phi: [0.647]                           # dimensionless
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]                   # dimensionless (FIRE does not use it; it is a coordinate)
  seeds: [1, 2, 3, 4, 5, 6, 7, 8]
  n_seeds: 0
extra_points: config/size_points.tsv
lammps:
  ranks: 1                               # two serial jobs use 2 cores better than one on 2 ranks
