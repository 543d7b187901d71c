# Tiny sweep for the end-to-end tests: 4 packings of 500 spheres, 8 runs, about a minute on 2 cores.
sweep:
  n_atoms: [500]
  k_n: [2000.0, 200000.0]
  phi: [0.65]
  inflation: [10.0, 30.0]
  drag_ratio: [0.0035]
  seeds: [11, 12]
  n_seeds: 0
analysis:
  min_count: 5
