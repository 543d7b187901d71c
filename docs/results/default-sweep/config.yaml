# Default sweep of kappamap: a crossover map from just above jamming (P/k_n ~ 1e-4) to
# phi = 0.70 (P/k_n ~ 4e-3) that runs in about 12 minutes with `make sweep` on 2 cores
# (see docs/performance.md).  Every key, its unit and its default are documented in
# src/kappamap/schemas/config.schema.yaml and config/README.md.
# Numbers in YAML: write 2.0e+5 or 200000 (PyYAML reads "2e5" as a string).

sweep:
  n_atoms: [2000]                       # phi_J = 0.611 at N = 2000 (docs/relaxation.md)
  k_n: [2000.0, 200000.0]               # lj pressure (Hertz); sets the damping ratios
  phi: [0.62, 0.63, 0.64, 0.66, 0.70]   # dimensionless
  inflation: [10.0, 30.0]               # percent of the centre sphere's radius
  drag_ratio: [0.0035]                  # dimensionless, gamma_drag / (2 sqrt(m k_n))
  n_seeds: 6                            # seeds derived from master_seed
  master_seed: 2022

extra_points: ""                        # optional TSV of irregular extra runs

simulation:
  protocol: fire                        # or damped-md (the paper's literal protocol)
  fire:                                 # min_style fire settings (docs/relaxation.md)
    timestep_factor: 0.2236             # FIRE step = 0.2236 sqrt(m / k_n) lj time
    tmax: 4.0
    dmax: 0.1                           # lj length
    delaystep: 20
    vdfmax: 1000000
    integrator: eulerimplicit
    max_iterations: 2000000
  gamma_n: 500.0                        # 1 / (lj time lj length), as in the paper
  phi_start: 0.25
  compress_time: 20.0                   # lj time
  timestep: null                        # null: dt = min(0.85 sqrt(m/k_n), 2.5 m/gamma_n)
  force_tolerance: 1.0e-7               # lj force, static (velocities zeroed), as in the paper
  ke_tolerance: 1.0e-14                 # lj energy per sphere
  max_steps_pack: 2000000
  max_steps_inflate: 1000000
  check_every: 100
  health_tolerance: 0.02

lammps:
  ranks: 1
  mpi: auto
  omp_threads: 0

analysis:
  shell_width: 1.0                      # lj length, one small-sphere diameter
  min_count: 10
  r_min: null
  r_max: null
  d2min_cutoff: 2.0                     # lj length, neighbours of the non-affine D2min

size_scaling:                           # results/size_scaling.nc, with 3 or more sizes N
  curves: fixed-phi                     # or fixed-pressure: phi changes with N along a curve
