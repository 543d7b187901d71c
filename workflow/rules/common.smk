# Shared helpers: config validation, the sweep table and per-point parameters.
import json
from dataclasses import asdict
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import min_version, validate

from kappamap.simulate import TEMPLATES, PackParams
from kappamap.sweep import protocol_id, read_extra_points, run_table

min_version("9.0")


validate(config, schema="../schemas/config.schema.yaml", set_default=True)

WORKDIR = Path.cwd()
LAMMPS_DIR = str(TEMPLATES)
RUNS = run_table(config["sweep"], read_extra_points(config["extra_points"]))
PACKS = RUNS.drop_duplicates("pack_id").set_index("pack_id", drop=False)
# one directory per simulation protocol: changing a fixed parameter adds runs, it never overwrites
RUN_ROOT = f"results/runs/protocol~{protocol_id(config['simulation'])}"
POINT = "n_atoms~[^/]+/k_n~[^/]+/phi~[^/]+/drag_ratio~[^/]+/seed~[^/]+"


wildcard_constraints:
    point=POINT,
    inflation="[0-9.]+",


def pack_params(wildcards):
    """Packing parameters of one point (kappamap.simulate.PackParams), as stored in its record."""
    try:
        row = PACKS.loc[wildcards.point]
    except KeyError:
        raise ValueError(f"{wildcards.point} is not a point of the configured sweep")
    return asdict(PackParams.from_config(row, config["simulation"]))


def inflation_value(wildcards):
    """Inflation [percent] of a run, from the sweep table."""
    return float(
        RUNS.loc[f"{wildcards.point}/inflation~{wildcards.inflation}"].inflation
    )


def run_labels(wildcards):
    """Labels of a run's figure in the Snakemake report: its parameters, with units."""
    row = RUNS.loc[f"{wildcards.point}/inflation~{wildcards.inflation}"]
    return {
        "N": str(int(row.n_atoms)),
        "k_n [lj pressure]": f"{row.k_n:g}",
        "phi": f"{row.phi:g}",
        "drag ratio": f"{row.drag_ratio:g}",
        "inflation [%]": f"{row.inflation:g}",
        "seed": str(int(row.seed)),
    }


def lammps_resources(kind):
    """Resources of a LAMMPS rule ("pack" or "inflate").

    Locally `threads` (= ranks) reserves the cores.  Under SLURM each rank is one
    task with one CPU; with more than one rank the `mpi` resource makes the
    executor start the script itself, which then launches the ranks with srun.
    """
    ranks = config["lammps"]["ranks"]
    resources = {
        "mem_mb": config["resources"][f"{kind}_mem_mb"],
        "runtime": config["resources"][f"{kind}_runtime"],
        "tasks": ranks,
        "cpus_per_task": max(1, config["lammps"]["omp_threads"]),
    }
    if ranks > 1:
        resources["mpi"] = "srun"
    return resources


def run_files(name):
    """One file per run of the sweep, e.g. run_files('result.json')."""
    return [f"{RUN_ROOT}/{run_id}/{name}" for run_id in RUNS.index]


def write_partial_phase_map():
    """After a failed job (with --keep-going), map the runs that did finish.

    The regular phase map needs every run; this writes
    results/phase_map.partial.nc (and its summary) from the results that
    exist, listing the missing runs and where their logs are.
    """
    from kappamap.phasemap import write_partial

    # hooks may run in another current directory: use the one the workflow started in.
    # (plain loops: names local to a hook are not visible inside comprehensions here)
    done, missing = [], {}
    for run_id in RUNS.index:
        result = WORKDIR / RUN_ROOT / run_id / "result.json"
        if result.exists():
            done.append(result)
        else:
            missing[run_id] = f"{RUN_ROOT}/{run_id}"
    if not done:
        return
    try:
        paths = write_partial(done, missing, WORKDIR / "results", config)
    except Exception as error:  # a hook must not hide the original failure
        print(f"kappamap: could not write the partial phase map: {error!r}")
        return
    print(
        f"kappamap: {len(missing)} run(s) failed or did not finish; "
        f"a phase map of the {len(done)} finished runs is in {paths[0]}"
    )


# Snakemake's own lock survives a SIGKILL and then blocks the next run until
# `--unlock`; the default profile turns it off (nolock) and this guard, which
# knows whether its owner is still alive, keeps two sweeps out of one directory.
GUARD = WORKDIR / ".snakemake" / "kappamap.pid"


def claim_workdir():
    """Refuse to start if another live sweep owns this directory; else own it."""
    import os

    if GUARD.exists():
        text = GUARD.read_text().strip()
        pid = int(text) if text.isdigit() else 0
        if pid and pid != os.getpid() and _alive(pid):
            raise WorkflowError(
                f"another kappamap sweep (pid {pid}) is running in this directory; "
                f"wait for it or stop it (a stale {GUARD} of a dead process is ignored)"
            )
    GUARD.parent.mkdir(parents=True, exist_ok=True)
    GUARD.write_text(str(os.getpid()))


def release_workdir():
    import os

    if GUARD.exists() and GUARD.read_text().strip() == str(os.getpid()):
        GUARD.unlink()


def _alive(pid):
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
