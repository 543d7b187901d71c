# Local Snakemake profile of kappamap: `make sweep` runs
#   snakemake --profile profiles/local
# It is deliberately NOT named profiles/default: Snakemake applies
# profiles/default as the workflow profile on every call and lets its keys
# override --profile, so local settings (cores, nolock, latency-wait) would leak
# into `--profile profiles/slurm`.  tests/test_profiles.py checks both profiles
# with Snakemake's own argument parser.
cores: 2
keep-going: true
rerun-incomplete: true
printshellcmds: true
show-failed-logs: true
rerun-triggers: [mtime, params, input, software-env, code]
latency-wait: 5
# Snakemake's lock outlives a killed run and would block the same command until
# --unlock; kappamap.workdir guards the directory instead (an flock that the
# kernel releases when the sweep's process ends, however it ends).
nolock: true
