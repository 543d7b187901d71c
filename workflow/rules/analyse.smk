# Analysis stage: displacement profile, both fits, and the per-run figure.


rule analyse:
    input:
        before=rules.pack.output.dump,
        after=rules.inflate.output.dump,
        record=rules.inflate.output.record,
    output:
        profile="results/runs/{point}/inflation~{inflation}/profile.nc",
        result="results/runs/{point}/inflation~{inflation}/result.json",
        figure=report(
            "results/runs/{point}/inflation~{inflation}/profile.png",
            category="Runs",
            caption="../report/run.rst",
        ),
    log:
        "results/runs/{point}/inflation~{inflation}/analyse.log",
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
