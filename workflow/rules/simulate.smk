# Simulation stage: one packing per point, one inflation per run, relaxed with
# config simulation.protocol (templates: kappamap/templates, package data).
# Each rule calls the package's console script (`kappamap pack`, `kappamap inflate`):
# a script: directive would cost Snakemake a read of the script for every job of
# the DAG.  How LAMMPS is launched (config "lammps") comes from threads and
# resources, not params, so that changing it triggers no rerun.  Resources:
# `threads` = ranks reserves the cores locally; under SLURM one task per rank
# (tasks, cpus_per_task), and `mpi` makes the executor start the command itself,
# which launches the ranks.
# Priorities are the expected seconds (kappamap.sweep.expected_seconds): the longest
# chains start first, and the short inflations and analyses fill the cores at the end.


rule pack:
    output:
        dump=f"{RUN_ROOT}/{{point}}/pack/state.dump",
        data=f"{RUN_ROOT}/{{point}}/pack/state.data",
        record=f"{RUN_ROOT}/{{point}}/pack/pack.json",
    log:
        lammps=f"{RUN_ROOT}/{{point}}/pack/log.lammps",
        kappamap=f"{RUN_ROOT}/{{point}}/pack/pack.log",
    priority: pack_priority
    conda:
        "../../envs/kappamap.yaml"
    threads: config["lammps"]["ranks"]
    resources:
        **lammps_resources("pack"),
    params:
        pack=pack_params,
        lammps_dir=LAMMPS_DIR,
    shell:
        "kappamap pack {params.pack:q} --record {output.record:q}"
        " --templates {params.lammps_dir:q} --lammps-log {log.lammps:q} --log {log.kappamap:q}"
        " --ranks {threads} --mpi {resources.lammps_mpi} --omp-threads {resources.lammps_omp_threads}"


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
        kappamap=f"{RUN_ROOT}/{{point}}/inflation~{{inflation}}/inflate.log",
    priority: inflate_priority
    conda:
        "../../envs/kappamap.yaml"
    threads: config["lammps"]["ranks"]
    resources:
        **lammps_resources("inflate"),
    params:
        inflation=inflation_value,
        limit_option=INFLATE_LIMIT_OPTION,
        limit=inflate_limit,
        lammps_dir=LAMMPS_DIR,
    shell:
        "kappamap inflate {input.record:q} --inflation {params.inflation} {params.limit_option} {params.limit}"
        " --record {output.record:q}"
        " --templates {params.lammps_dir:q} --lammps-log {log.lammps:q} --log {log.kappamap:q}"
        " --ranks {threads} --mpi {resources.lammps_mpi} --omp-threads {resources.lammps_omp_threads}"
