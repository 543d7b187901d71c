# Overlay of config/size.yaml: the size study with N = 42876 (seeds 1-5 of the soft case, 1-8 of the stiff case).
#   snakemake --profile profiles/slurm --configfile config/size.yaml config/size-full.yaml
# See docs/size-scaling.md for its cost.
extra_points: config/size_points_full.tsv
resources:
  pack_runtime: 600                      # minutes; the soft packing at N = 42876 needs hours of 2 cores
  inflate_runtime: 300                   # minutes
