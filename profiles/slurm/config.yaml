# Snakemake 9 profile for the SLURM executor plugin
# (snakemake-executor-plugin-slurm 2.8.x, tested against Debian 12 SLURM 22.05
# on the one-node test cluster from tests/slurm/start-cluster.sh).
# Use: snakemake --profile profiles/slurm  (nothing else is applied implicitly:
# the local settings live in profiles/local, not in profiles/default)
executor: slurm
jobs: 4
latency-wait: 10
restart-times: 0
printshellcmds: true
keep-going: true
rerun-incomplete: true
# The plugin's first sacct status check is after 40 s by default; on the
# local test cluster jobs finish in seconds, so poll early.
slurm-init-seconds-before-status-checks: 5
# Keep SLURM logs of successful jobs (.snakemake/slurm_logs/) for debugging.
slurm-keep-successful-logs: true
default-resources:
  slurm_account: kappamap
  slurm_partition: debug
  mem_mb: 1000
  runtime: 30
