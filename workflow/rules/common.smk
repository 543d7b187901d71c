# Shared helpers: config validation, the sweep table and per-point parameters.
import json
from dataclasses import asdict
from functools import cache
import gc
import os
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import min_version, validate

from kappamap.cli import JsonOption, put_console_script_on_path
from kappamap.codedigest import aggregation_digest, analysis_digest
from kappamap.config import SCHEMA
from kappamap.files import InputError
from kappamap.protocol import PackParams
from kappamap.simulate import TEMPLATES, inflation_limit_kept, limits_kept
from kappamap.sweep import (
    PACK_KEYS,
    expected_seconds,
    normalise_protocol,
    protocol_id,
    read_extra_points,
    run_table,
)
from kappamap.workdir import WorkdirBusy, claim_workdir, release_workdir

min_version("9.0")

# Building the DAG of a large sweep allocates millions of small objects that all live
# until Snakemake exits; with Python's default thresholds the cyclic garbage collector
# rescans the whole heap again and again while they are made (docs/performance.md).
gc.set_threshold(100_000, 50, 100)


validate(config, schema=str(SCHEMA), set_default=True)
# 500 and 500.0 are the same physics: one fingerprint, one set of params
config["simulation"] = normalise_protocol(config["simulation"])

WORKDIR = Path.cwd()
LAMMPS_DIR = str(TEMPLATES)
# the rules call the `kappamap` console script of the Python that runs Snakemake
put_console_script_on_path()
try:
    RUNS = run_table(config["sweep"], read_extra_points(config["extra_points"]))
except InputError as error:
    raise WorkflowError(f"kappamap: {error}") from None
PACKS = RUNS.drop_duplicates("pack_id").set_index("pack_id", drop=False)
# one directory per simulation protocol: changing a fixed parameter adds runs, it never overwrites
RUN_ROOT = f"results/runs/protocol~{protocol_id(config['simulation'])}"
# the package code of the analysis and of the aggregation: a change reruns them, not LAMMPS
ANALYSIS_DIGEST = analysis_digest()
AGGREGATION_DIGEST = aggregation_digest()
POINT = "~[^/]+/".join(PACK_KEYS) + "~[^/]+"  # n_atoms~[^/]+/k_n~[^/]+/.../seed~[^/]+


wildcard_constraints:
    point=POINT,
    inflation="[0-9.]+",


# Per-job lookups are dict gets: these functions run once or twice for each of the
# sweep's jobs while the DAG is built, where a pandas .loc costs about 0.1 ms.
PACK_ROWS = PACKS.to_dict("index")
RUN_ROWS = RUNS.to_dict("index")
INFLATIONS = RUNS.groupby("pack_id")["inflation"].apply(list).to_dict()


@cache
def _existing_record(path):
    """A record this directory already holds (None if absent or unreadable)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def pack_params(wildcards):
    """Packing parameters of one point (kappamap.protocol.PackParams), as stored in its record.

    A packing that did not stop at its step limit keeps the limits it ran under
    (kappamap.simulate.limits_kept), so that a changed limit reruns only the packings
    that reached the old one (the params trigger)."""
    try:
        row = PACK_ROWS[wildcards.point]
    except KeyError:
        raise ValueError(f"{wildcards.point} is not a point of the configured sweep")
    params = PackParams.from_config(row, config["simulation"])
    record = _existing_record(f"{RUN_ROOT}/{wildcards.point}/pack/pack.json")
    return JsonOption(asdict(limits_kept(params, record)))


# the inflation's relaxation limit, in the protocol's own unit
INFLATE_LIMIT_OPTION, INFLATE_LIMIT = (
    ("--max-iterations", config["simulation"]["fire"]["max_iterations"])
    if config["simulation"]["protocol"] == "fire"
    else ("--max-steps", config["simulation"]["max_steps_inflate"])
)


def inflate_limit(wildcards):
    """Step or iteration limit of one inflation: the config's, or the one an existing run that did
    not stop at its limit ran under (kappamap.simulate.inflation_limit_kept)."""
    record = _existing_record(
        f"{RUN_ROOT}/{wildcards.point}/inflation~{wildcards.inflation}/run.json"
    )
    return inflation_limit_kept(INFLATE_LIMIT, record)


@cache
def _expected_seconds(point, inflation=None):
    row = PACK_ROWS[point]
    sim = config["simulation"]
    return expected_seconds(
        int(row["n_atoms"]),
        float(row["k_n"]),
        float(row["phi"]),
        inflation,
        compress_time=float(sim["compress_time"]),
        gamma_n=float(sim["gamma_n"]),
    )


def pack_priority(wildcards):
    """Priority of a packing: the expected seconds of it and its inflations (longest chains first)."""
    point = wildcards.point
    if point not in PACK_ROWS:
        return 0
    return _expected_seconds(point) + sum(
        _expected_seconds(point, i) for i in INFLATIONS[point]
    )


def inflate_priority(wildcards):
    """Priority of an inflation: its expected seconds."""
    try:
        return _expected_seconds(wildcards.point, inflation_value(wildcards))
    except KeyError:
        return 0


def inflation_value(wildcards):
    """Inflation [percent] of a run, from the sweep table."""
    return float(
        RUN_ROWS[f"{wildcards.point}/inflation~{wildcards.inflation}"]["inflation"]
    )


def run_labels(wildcards):
    """Labels of a run's figure in the Snakemake report: its parameters, with units."""
    row = RUN_ROWS[f"{wildcards.point}/inflation~{wildcards.inflation}"]
    return {
        "N": str(int(row["n_atoms"])),
        "k_n [lj pressure]": f"{row['k_n']:g}",
        "phi": f"{row['phi']:g}",
        "drag ratio": f"{row['drag_ratio']:g}",
        "inflation [%]": f"{row['inflation']:g}",
        "seed": str(int(row["seed"])),
    }


def lammps_resources(kind):
    """Resources of a LAMMPS rule ("pack" or "inflate").

    Locally `threads` (= ranks) reserves the cores.  Under SLURM each rank is one
    task with one CPU; with more than one rank the `mpi` resource makes the
    executor start the command itself, which then launches the ranks with srun.
    `lammps_mpi` and `lammps_omp_threads` pass config "lammps" to the command:
    as resources, unlike params, a change of them reruns nothing.
    """
    ranks = config["lammps"]["ranks"]
    resources = {
        "mem_mb": config["resources"][f"{kind}_mem_mb"],
        "runtime": config["resources"][f"{kind}_runtime"],
        "tasks": ranks,
        "cpus_per_task": max(1, config["lammps"]["omp_threads"]),
        "lammps_mpi": config["lammps"]["mpi"],
        "lammps_omp_threads": config["lammps"]["omp_threads"],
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


def missing_run_outputs(wildcards):
    """Per-run files that are missing where Snakemake would not rebuild them.

    Snakemake does not rerun a job for a missing output when everything
    downstream of it is up to date (a deleted result.json would stay deleted
    and the map stale), nor for a missing output that no job needs (a deleted
    profile.png); naming these files as targets rebuilds them, and then the
    phase map.  Without a phase map, runs whose directory does not exist yet
    are built through the phase map's inputs, so only started runs are checked
    (a fresh sweep adds no targets to the DAG).
    """
    every_run = (WORKDIR / "results" / "phase_map.nc").exists()
    # plain strings and os.path: this runs over every run of the sweep
    root = f"{WORKDIR}/"
    candidates = []
    groups = [(rules.pack.output, [{"point": p} for p in PACKS.index])]
    groups.append(
        (
            [*rules.inflate.output, *rules.analyse.output],
            [
                {"point": p, "inflation": r[r.rindex("~") + 1 :]}
                for r, p in zip(RUNS.index, RUNS["pack_id"])
            ],
        )
    )
    for templates, keys in groups:
        for values in keys:
            paths = [t.format(**values) for t in templates]
            if every_run or os.path.isdir(root + os.path.dirname(paths[0])):
                candidates += paths
    return [path for path in candidates if not os.path.exists(root + path)]


def size_scaling_targets():
    """The size-scaling outputs, when the sweep has at least kappamap.sizescaling.MIN_SIZES sizes."""
    sizes = RUNS.n_atoms.nunique()
    # no scaling with one size: spare every call the import of scipy.stats
    if sizes < 2:
        return []
    from kappamap.sizescaling import MIN_SIZES

    if sizes < MIN_SIZES:
        return []
    return [
        "results/size_scaling.nc",
        "results/size_scaling.png",
        "results/size_scaling.pdf",
    ]


def check_size_curves():
    """Refuse fixed-pressure size curves (config size_scaling.curves) that the sweep cannot make.

    Only when the size scaling runs (size_scaling_targets): a fixed-pressure curve
    joins the one phi of every size, so a size with several phis on one curve is a
    config error, reported here before any job starts rather than after the sweep.
    """
    if (
        config["size_scaling"]["curves"] != "fixed-pressure"
        or not size_scaling_targets()
    ):
        return
    from kappamap.sizescaling import phis_per_size_conflict

    conflict = phis_per_size_conflict(RUNS)
    if conflict:
        raise WorkflowError(
            f"kappamap: config size_scaling.curves = fixed-pressure: {conflict}"
            " (use fixed-phi, or one phi per size)"
        )


check_size_curves()


def claim():
    """onstart: refuse a second sweep in this directory (kappamap.workdir)."""
    try:
        claim_workdir(WORKDIR)
    except WorkdirBusy as error:
        raise WorkflowError(str(error)) from None


def release():
    release_workdir(WORKDIR)
