# Default Snakemake profile of kappamap (used when you pass --profile profiles/default;
# `make sweep` does).
cores: 2
keep-going: true
rerun-incomplete: true
printshellcmds: true
show-failed-logs: true
rerun-triggers: [mtime, params, input, software-env, code]
latency-wait: 5
# Snakemake's lock outlives a killed run and would block the same command until
# --unlock; workflow/rules/common.smk guards the directory instead (it knows
# whether the sweep that owns it is still alive).
nolock: true
