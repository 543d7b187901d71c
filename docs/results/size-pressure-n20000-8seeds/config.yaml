# Size study at a fixed distance from jamming (issue 11's test as posed): the soft case
# k_n = 2000 lj pressure at P/k_n of about 2e-4, the paper's soft pressure at N = 42876.
# At fixed phi the distance from jamming shrinks with N (phi_J rises through the wall layer),
# so phi here grows with N, from the wall-layer model of docs/relaxation.md,
# P/k_n = 0.25 (phi - phi_J(N))^1.68:
#   N = 2000: phi = 0.626;  5000: 0.634;  10000: 0.639;  20000: 0.644
# The grid below is N = 2000; every other run is a row of config/size_pressure_points.tsv.
# The measured P/k_n of every point is in the summary; see docs/size-scaling.md.
# The whole study, with results/size_scaling.nc on the fixed-pressure curves:
#   .venv/bin/snakemake --profile profiles/local --configfile config/size-pressure.yaml
# One size (targets go before --configfile):
#   .venv/bin/snakemake --profile profiles/local \
#       $(.venv/bin/kappamap runs --configfile config/size-pressure.yaml --match n_atoms~2000/) \
#       --configfile config/size-pressure.yaml
sweep:
  n_atoms: [2000]
  k_n: [2000.0]                          # lj pressure
  phi: [0.626]                           # dimensionless
  inflation: [10.0, 30.0]                # percent
  drag_ratio: [0.0035]                   # dimensionless (FIRE does not use it; it is a coordinate)
  seeds: [1, 2, 3, 4, 5, 6, 7, 8]
  n_seeds: 0
extra_points: config/size_pressure_points.tsv
lammps:
  ranks: 1                               # two serial jobs use 2 cores better than one on 2 ranks
size_scaling:
  curves: fixed-pressure                 # join the one phi of every size into one curve
