# Simulation stage: one packing per point, one inflation per run, relaxed with
# config simulation.protocol (templates: kappamap/templates, package data).
# How LAMMPS is launched (config "lammps") is read by the scripts, not passed as
# params, so that changing it triggers no rerun.  Resources: `threads` = ranks
# reserves the cores locally; under SLURM one task per rank (tasks, cpus_per_task),
# and `mpi` makes the executor start the script itself, which launches the ranks.
# Priorities are the expected seconds (kappamap.sweep.expected_seconds): the longest
# chains start first, and the short inflations and analyses fill the cores at the end.


rule pack:
    output:
        dump=f"{RUN_ROOT}/{{point}}/pack/state.dump",
        data=f"{RUN_ROOT}/{{point}}/pack/state.data",
        record=f"{RUN_ROOT}/{{point}}/pack/pack.json",
    log:
        lammps=f"{RUN_ROOT}/{{point}}/pack/log.lammps",
        script=f"{RUN_ROOT}/{{point}}/pack/pack.log",
    priority: pack_priority
    conda:
        "../../envs/kappamap.yaml"
    threads: config["lammps"]["ranks"]
    resources:
        **lammps_resources("pack"),
    params:
        pack=pack_params,
        lammps_dir=LAMMPS_DIR,
    script:
        "../../scripts/pack.py"


rule inflate:
    input:
        data=rules.pack.output.data,
        dump=rules.pack.output.dump,
        record=rules.pack.output.record,
    output:
        dump=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/state.dump",
        record=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/run.json",
    log:
        lammps=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/log.lammps",
        script=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/inflate.log",
    priority: inflate_priority
    conda:
        "../../envs/kappamap.yaml"
    threads: config["lammps"]["ranks"]
    resources:
        **lammps_resources("inflate"),
    params:
        inflation=inflation_value,
        max_steps=config["simulation"]["max_steps_inflate"],
        lammps_dir=LAMMPS_DIR,
    script:
        "../../scripts/inflate.py"
