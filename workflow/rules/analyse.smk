# Analysis stage: displacement profile, both fits, and the per-run figure.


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
        analysis=config["analysis"],
    script:
        "../../scripts/analyse.py"
