# Analysis stage: displacement profile, both fits, and the per-run figure
# (`kappamap analyse`, the package's console script: see simulate.smk).


rule analyse:
    input:
        before=rules.pack.output.dump,
        after=rules.inflate.output.dump,
        record=rules.inflate.output.record,
    output:
        profile=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/profile.nc",
        result=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/result.json",
        figure=report(
            f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/profile.png",
            category="Runs",
            caption="../report/run.rst",
            labels=run_labels,
        ),
    log:
        f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/analyse.log",
    conda:
        "../../envs/kappamap.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        analysis=JsonOption(config["analysis"]),
        # not used by the command: a change of the analysis code reruns the job (params trigger)
        code=ANALYSIS_DIGEST,
    shell:
        "kappamap analyse {input.record:q} --before {input.before:q} --after {input.after:q}"
        " --profile {output.profile:q} --figure {output.figure:q} --result {output.result:q}"
        " --analysis {params.analysis:q} --log {log:q}"
