# The seed-scatter data set of validation/seed_scatter.yaml (N = 4000, 12 points x 8 seeds,
# damped MD) with new packings: another master seed.  Given to snakemake after that file.
simulation:
  protocol: damped-md
sweep:
  master_seed: 2026
