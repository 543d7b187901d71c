# Seed-scatter data set: the default sweep's 6 points with 8 seeds each (N = 4000,
# damped-MD protocol).  The error model of the shell means is validated against
# the scatter between these seeds (7 degrees of freedom per point, 42 pooled).
sweep:
  n_atoms: [4000]
  k_n: [2000.0, 20000.0, 200000.0]
  phi: [0.65, 0.70]
  inflation: [10.0, 30.0]
  drag_ratio: [0.0035]
  n_seeds: 8
  master_seed: 2022
