# Phase map: every run's result combined by its coordinates, seed ensembles, figures, report.
# These rules keep script: adapters (scripts/), unlike the per-run rules: each is one job
# per sweep, so reading its script costs the DAG nothing, and phase_map hands the whole
# validated config to kappamap.phasemap.build_phase_map, which a command line would not.


rule phase_map:
    input:
        results=run_files("result.json"),
    output:
        phase_map="results/phase_map.nc",
        summary="results/phase_map_summary.nc",
    log:
        "results/logs/phase_map.log",
    conda:
        "../../envs/kappamap.yaml"
    # the joint fits of the points run in this many processes (kappamap.phasemap.fit_points);
    # Snakemake gives at most --cores, and under SLURM it is the job's cpus_per_task
    threads: 2
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        analysis=config["analysis"],
        # a change of the aggregation code reruns the job (params trigger)
        code=AGGREGATION_DIGEST,
    script:
        "../../scripts/phase_map.py"


rule report:
    input:
        phase_map=rules.phase_map.output.phase_map,
        summary=rules.phase_map.output.summary,
    output:
        html="results/report.html",
        figure=report(
            "results/phase_map.png",
            category="Phase map",
            caption="../report/phase_map.rst",
        ),
        ensembles=report(
            "results/ensemble_profiles.png",
            category="Phase map",
            caption="../report/ensembles.rst",
        ),
        scatter=report(
            "results/kappa_scatter.png",
            category="Phase map",
            caption="../report/kappa_scatter.rst",
        ),
        crossover=report(
            "results/crossover.png",
            category="Phase map",
            caption="../report/crossover.rst",
        ),
        pdfs=[
            "results/crossover.pdf",
            "results/phase_map.pdf",
            "results/ensemble_profiles.pdf",
            "results/kappa_scatter.pdf",
        ],
    log:
        "results/logs/report.log",
    conda:
        "../../envs/kappamap.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        code=AGGREGATION_DIGEST,
    script:
        "../../scripts/report.py"


rule size_scaling:
    input:
        summary=rules.phase_map.output.summary,
    output:
        scaling="results/size_scaling.nc",
        figure=report(
            "results/size_scaling.png",
            category="Phase map",
            caption="../report/size_scaling.rst",
        ),
        pdf="results/size_scaling.pdf",
    log:
        "results/logs/size_scaling.log",
    conda:
        "../../envs/kappamap.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        # only this rule reads config size_scaling: changing it reruns this job alone
        curves=config["size_scaling"]["curves"],
        code=AGGREGATION_DIGEST,
    script:
        "../../scripts/size_scaling.py"
