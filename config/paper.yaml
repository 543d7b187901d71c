# The paper's cases at its size, N = 42876 = 35^3 + 1 (Charan, Moshe, Procaccia,
# arXiv 2209.05311):
#   k_n = 2e5,  phi = 0.70,  30 %   quasi-elastic in the paper
#   k_n = 2000, phi = 0.647, 10 %   kappa = 0.887 in the paper
#   k_n = 2000, phi = 0.647, 30 %   (the text's variant of the same figure)
#   k_n = 2000, phi = 0.649, 30 %   kappa = 0.669 in the paper (caption; the text says 10 %)
#   k_n = 2000, phi = 0.649, 10 %   (the text's variant)
# with seeds 1-5 (the stiff case 1-3).  The grid below gives the phi = 0.647 cases; the
# others come from config/paper_points.tsv.  Cost estimate:
# docs/paper-scale.md.  Run one point, e.g.
#   snakemake --profile profiles/local $(kappamap runs --configfile config/paper.yaml \
#       --match k_n~2000/phi~0.6470 --match seed~1/) --configfile config/paper.yaml
# (targets go before --configfile, which takes every path that follows it)
# or everything with `snakemake --profile profiles/local --configfile config/paper.yaml`.
sweep:
  n_atoms: [42876]
  k_n: [2000.0]
  phi: [0.647]
  inflation: [10.0, 30.0]
  drag_ratio: [0.0035]
  seeds: [1, 2, 3, 4, 5]
  n_seeds: 0
extra_points: config/paper_points.tsv
lammps:
  ranks: 2
resources:
  pack_runtime: 600
  inflate_runtime: 300
