# kappamap: quasi-elastic versus anomalous (dipole-screened) response of 3D
# amorphous packings to an inflated centre sphere.  See README.md.

from kappamap.files import load_yaml

# Snakemake's own message for a YAML syntax error names neither file nor line
load_yaml("config/config.yaml", "config file")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/analyse.smk"
include: "workflow/rules/phase_map.smk"


onstart:
    claim()


onsuccess:
    release()


onerror:
    release()
    write_partial_phase_map()


rule all:
    default_target: True
    input:
        "results/phase_map.nc",
        "results/phase_map_summary.nc",
        "results/report.html",
        size_scaling_targets(),
        missing_run_outputs,
