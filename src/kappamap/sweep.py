"""The sweep as a table of points, with a fixed number format in paths.

A *packing* is one (n_atoms, k_n, phi, drag_ratio, seed); a *run* is a packing
plus one inflation.  Both get a directory name built from their parameters
with a fixed format per parameter (``0.65`` and ``0.650`` are the same point,
and so are ``2.0e+5`` and ``200000``), in the ``name~value`` style of
``snakemake.utils.Paramspace``.  Names are only ever built from values, never
parsed back: aggregation reads the parameters stored in each run's record.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from importlib import resources
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from kappamap.codedigest import code_lines, simulation_physics_digest
from kappamap.files import InputError, check_text_file

EXTRA_POINTS_SCHEMA = Path(str(resources.files("kappamap") / "schemas" / "extra_points.schema.yaml"))
"""Schema of one row of the ``extra_points`` TSV."""
TEMPLATES = Path(str(resources.files("kappamap") / "templates"))
"""The LAMMPS input templates (package data of kappamap)."""
DEFAULT_MAX_RUNS = 20_000
"""Default of ``sweep.max_runs``: larger sweeps are refused before the DAG is built."""

PACK_KEYS = ("n_atoms", "k_n", "phi", "drag_ratio", "seed")
"""Parameters that define a packing, in path order."""
RUN_KEYS = (*PACK_KEYS, "inflation")
"""Parameters that define a run (a packing plus an inflation)."""

FORMATS: dict[str, str] = {
    "n_atoms": "{:d}",
    "k_n": "{:.6g}",
    "phi": "{:.4f}",
    "drag_ratio": "{:.4g}",
    "seed": "{:d}",
    "inflation": "{:.2f}",
}
"""Fixed number format of each parameter in paths."""

TYPES: dict[str, type] = {
    "n_atoms": int, "k_n": float, "phi": float, "drag_ratio": float, "seed": int,
    "inflation": float,
}

MAX_SEED = 900_000_000
"""LAMMPS random seeds must be positive and below this."""


def format_value(key: str, value: Any) -> str:
    """``value`` of parameter ``key`` in its fixed path format."""
    return FORMATS[key].format(TYPES[key](value))


def canonical(key: str, value: Any) -> int | float:
    """The value a point stores: the parsed form of its path format, so equal paths mean equal values."""
    return TYPES[key](format_value(key, value))


def pack_id(point: Mapping[str, Any]) -> str:
    """Directory of a packing, e.g. ``n_atoms~2000/k_n~2000/phi~0.6500/drag_ratio~0.0035/seed~1``."""
    return "/".join(f"{k}~{format_value(k, point[k])}" for k in PACK_KEYS)


def inflation_dir(inflation: float) -> str:
    """Sub-directory of a run inside its packing directory, e.g. ``inflation~30.00``."""
    return f"inflation~{format_value('inflation', inflation)}"


def derive_seeds(n_seeds: int, master_seed: int) -> list[int]:
    """``n_seeds`` distinct LAMMPS seeds in [1, MAX_SEED) from a master seed (reproducible)."""
    rng = np.random.default_rng(master_seed)
    seeds: list[int] = []
    seen: set[int] = set()  # O(1) membership: the derivation stays linear in n_seeds
    while len(seeds) < n_seeds:
        s = int(rng.integers(1, MAX_SEED))
        if s not in seen:
            seen.add(s)
            seeds.append(s)
    return seeds


def sweep_seeds(sweep: Mapping[str, Any]) -> list[int]:
    """Seeds of the sweep: the explicit list ``seeds`` plus ``n_seeds`` derived from ``master_seed``."""
    seeds = [int(s) for s in sweep.get("seeds", [])]
    n_seeds = int(sweep.get("n_seeds", 0) or 0)
    if n_seeds:
        explicit = set(seeds)
        seeds += [s for s in derive_seeds(n_seeds, int(sweep.get("master_seed", 1))) if s not in explicit]
    return seeds


def run_table(sweep: Mapping[str, Any], extra_points: pd.DataFrame | None = None) -> pd.DataFrame:
    """All runs of a sweep: the full grid of the lists in ``sweep`` plus extra points.

    Parameters
    ----------
    sweep : mapping
        Lists ``n_atoms``, ``k_n``, ``phi``, ``drag_ratio``, ``inflation`` and the
        seeds (see :func:`sweep_seeds`).
    extra_points : DataFrame, optional
        Extra runs, one per row, with columns ``RUN_KEYS``.

    Returns
    -------
    DataFrame
        One row per distinct run with the canonical parameter values and the
        columns ``pack_id`` and ``run_id``, indexed by ``run_id``, sorted.
    """
    for key in RUN_KEYS:
        if key != "seed" and (isinstance(sweep[key], (str, bytes)) or not isinstance(sweep[key], Sequence)):
            raise InputError(f"sweep.{key} must be a list of numbers, got {sweep[key]!r}")
    max_runs = int(sweep.get("max_runs", DEFAULT_MAX_RUNS))
    n_extra = 0 if extra_points is None else len(extra_points)
    n_seeds = len(sweep.get("seeds", [])) + int(sweep.get("n_seeds", 0) or 0)
    n_grid = n_seeds * math.prod(len(sweep[k]) for k in RUN_KEYS if k != "seed")
    if n_grid + n_extra > max_runs:
        raise InputError(
            f"the sweep has {n_grid + n_extra} runs (grid {n_grid}, extra points {n_extra}), more than "
            f"sweep.max_runs = {max_runs}; Snakemake builds two jobs per run before starting any, "
            "so split the sweep or raise sweep.max_runs")
    seeds = sweep_seeds(sweep)
    lists: dict[str, Sequence[Any]] = {k: list(sweep[k]) for k in RUN_KEYS if k != "seed"}
    lists["seed"] = seeds
    grid = [dict(zip(RUN_KEYS, combo)) for combo in itertools.product(*(lists[k] for k in RUN_KEYS))]
    rows = grid
    if extra_points is not None and len(extra_points):
        missing = [k for k in RUN_KEYS if k not in extra_points.columns]
        if missing:
            raise ValueError(f"extra points table lacks columns {missing}; it needs {list(RUN_KEYS)}")
        rows = rows + extra_points[list(RUN_KEYS)].to_dict("records")
    table = pd.DataFrame([{k: canonical(k, row[k]) for k in RUN_KEYS} for row in rows],
                         columns=list(RUN_KEYS))
    table["pack_id"] = [pack_id(row) for row in table.to_dict("records")]
    table["run_id"] = [f"{pid}/{inflation_dir(inf)}" for pid, inf in zip(table["pack_id"], table["inflation"])]
    table = table.drop_duplicates("run_id").set_index("run_id", drop=False).sort_index()
    return table


def read_extra_points(path: str | Path | None, schema_path: str | Path = EXTRA_POINTS_SCHEMA) -> pd.DataFrame | None:
    """Read and validate the optional TSV of extra runs; None or '' gives None.

    The file has a header line naming the columns ``RUN_KEYS`` (any order) and
    one run per line; ``#`` starts a comment line.  Every cell is checked
    against ``src/kappamap/schemas/extra_points.schema.yaml`` (type and range).

    Returns
    -------
    DataFrame or None
        One row per run, columns ``RUN_KEYS``, integers as int and the rest as float.

    Raises
    ------
    InputError
        Naming the file, line and column of the first bad cell (not a number, a
        seed that is not an integer, a value out of range), or a missing or
        unknown column.
    """
    if not path:
        return None
    path = check_text_file(path, "extra_points table")
    schema = yaml.safe_load(Path(schema_path).read_text())
    props = schema["properties"]
    rows = [(n, line.rstrip("\r").split("\t")) for n, line in enumerate(path.read_text().split("\n"), 1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{path}: extra_points table has no header line")
    header_line, header = rows[0]
    header = [h.strip() for h in header]
    missing = [k for k in schema["required"] if k not in header]
    unknown = [h for h in header if h not in props]
    if missing or unknown:
        raise InputError(f"{path}: line {header_line}: columns must be {list(RUN_KEYS)} (tab-separated); "
                         f"missing {missing}, unknown {unknown}")
    records = []
    for line_no, cells in rows[1:]:
        if len(cells) != len(header):
            raise InputError(f"{path}: line {line_no}: {len(cells)} cells where the header has {len(header)} "
                             "(columns are separated by tabs)")
        record: dict[str, int | float] = {}
        for name, cell in zip(header, cells):
            record[name] = _extra_cell(path, line_no, name, cell.strip(), props[name])
        records.append(record)
    return pd.DataFrame(records, columns=header)[list(RUN_KEYS)]


def _extra_cell(path: Path, line_no: int, name: str, cell: str, rule: Mapping[str, Any]) -> int | float:
    """One validated cell of the extra_points table."""
    where = f"{path}: line {line_no}, column {name}"
    try:
        value = float(cell)
    except ValueError:
        raise InputError(f"{where}: {cell!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {cell!r} is not a finite number")
    if rule["type"] == "integer":
        if not value.is_integer():
            raise InputError(f"{where}: {cell!r} must be an integer")
        value = int(value)
    unit = "" if rule.get("unit") in (None, "dimensionless") else f" {rule['unit']}"
    bounds = [("minimum", value < rule.get("minimum", -math.inf), ">="),
              ("exclusiveMinimum", value <= rule.get("exclusiveMinimum", -math.inf), ">"),
              ("maximum", value > rule.get("maximum", math.inf), "<="),
              ("exclusiveMaximum", value >= rule.get("exclusiveMaximum", math.inf), "<")]
    for key, broken, op in bounds:
        if broken:
            raise InputError(f"{where}: {cell}{unit} is out of range (must be {op} {rule[key]})")
    return value


def normalise_protocol(simulation: Mapping[str, Any], schema: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``simulation`` with every value in its schema type: ``500`` -> ``500.0`` for a number,
    ``2000000.0`` -> ``2000000`` for an integer, so equal physics gives equal fingerprints.
    Nested blocks (``fire:``) are normalised by their own sub-schema.

    Parameters
    ----------
    simulation : mapping
        The ``simulation:`` section of the config.
    schema : mapping, optional
        JSON schema of ``simulation`` (with ``properties``); by default that of
        ``src/kappamap/schemas/config.schema.yaml``.
    """
    if schema is None:
        from kappamap.config import SCHEMA

        schema = yaml.safe_load(Path(SCHEMA).read_text())["properties"]["simulation"]
    props = schema.get("properties", {})
    out: dict[str, Any] = {}
    for key, value in simulation.items():
        sub = props.get(key, {})
        kind = sub.get("type")
        kinds = set(kind) if isinstance(kind, list) else {kind}
        if isinstance(value, Mapping):
            out[key] = normalise_protocol(value, sub)
        elif isinstance(value, bool) or value is None:
            out[key] = value
        elif "integer" in kinds and isinstance(value, float) and value.is_integer():
            out[key] = int(value)
        elif "number" in kinds and isinstance(value, int):
            out[key] = float(value)
        else:
            out[key] = value
    return out


def templates_digest(templates: str | Path = TEMPLATES) -> str:
    """Fingerprint of the LAMMPS input templates' content (SHA-256, 12 hex digits).

    Every ``*.in`` file of ``templates`` enters by name and content, without its
    whole-line comments, blank lines and trailing blanks: editing a comment does not
    change the fingerprint, changing a command or a value does.
    """
    digest = hashlib.sha256()
    for path in sorted(Path(templates).glob("*.in")):
        digest.update(f"{path.name}\n{code_lines(path.read_text())}\n\0".encode())
    return digest.hexdigest()[:12]


STEP_LIMIT_KEYS = ("max_steps_pack", "max_steps_inflate")
"""Step limits of ``simulation:``: resources, not physics (see :func:`protocol_id`)."""
FIRE_STEP_LIMIT_KEYS = ("max_iterations",)
"""The same in ``simulation: fire:``."""


def without_step_limits(simulation: Mapping[str, Any]) -> dict[str, Any]:
    """``simulation`` without its step and iteration limits (:data:`STEP_LIMIT_KEYS`)."""
    out = {k: v for k, v in simulation.items() if k not in STEP_LIMIT_KEYS}
    if isinstance(out.get("fire"), Mapping):
        out["fire"] = {k: v for k, v in out["fire"].items() if k not in FIRE_STEP_LIMIT_KEYS}
    return out


def protocol_id(simulation: Mapping[str, Any], templates: str | Path = TEMPLATES,
                physics_code: str | None = None) -> str:
    """Short fingerprint of the simulation protocol (8 hex digits).

    The protocol is the fixed simulation parameters (tolerances, damping, ...), the LAMMPS templates that run them (:func:`templates_digest`) and
    the Python code that takes part in the physics (the wall force of FIRE, the random
    start: ``physics_code``, default
    :func:`kappamap.codedigest.simulation_physics_digest`).  Runs made with different
    protocols live in different directories, so changing the protocol, in the config,
    a template or that code, never overwrites what an earlier protocol computed.

    The step and iteration limits are left out: they bound the work, not the physics.
    A relaxation that converged is the same under any larger limit (a serial LAMMPS run
    repeats bit for bit, and the limit only ends the run), so a changed limit keeps the
    directory, and the workflow reruns only the relaxations that stopped at their limit
    (:func:`kappamap.simulate.limits_kept`).
    """
    simulation = without_step_limits(normalise_protocol(simulation))
    canonical_json = json.dumps({"simulation": {k: simulation[k] for k in sorted(simulation)},
                                 "templates": templates_digest(templates),
                                 "physics_code": physics_code or simulation_physics_digest()}, sort_keys=True)
    return hashlib.sha256(canonical_json.encode()).hexdigest()[:8]


ATOM_ITERATION_SECONDS = 1.8e-7
"""Serial LAMMPS seconds per sphere and FIRE iteration, measured at N = 2000-4000 under a load
of 1.1-2.2 (bench/bench_near_jamming.py); a damped-MD step of the compression costs 1.4e-7."""
PHI_J_LIMIT, PHI_J_SLOPE = 0.6435, 0.405
"""phi_J(N) = PHI_J_LIMIT - PHI_J_SLOPE N^(-1/3) through the FIRE jamming fractions measured at
N = 1000 (0.603) and N = 4000 (0.618); used only to rank jobs by their expected cost."""
MIN_DISTANCE_FROM_JAMMING = 0.004
"""phi - phi_J is clipped to at least this in the cost model (the iterations diverge at phi_J)."""
PACK_ITERATIONS = (19_600.0, 0.53, 0.66)
"""FIRE iterations of a packing, I0 (N / 2000)^b ((phi - phi_J) / 0.02)^-a, as (I0, b, a):
least squares in log over bench/results/near_jamming.json."""
INFLATE_ITERATIONS = (6_100.0, 0.58, 0.95)
"""FIRE iterations of an inflation (10 and 30 % pooled), as :data:`PACK_ITERATIONS`."""


def expected_seconds(n_atoms: int, k_n: float, phi: float, inflation: float | None = None,
                     compress_time: float = 20.0, gamma_n: float = 500.0) -> float:
    """Expected serial wall time of one packing (``inflation`` None) or one inflation [s].

    A rough model, used only to start the longest jobs first (Snakemake priorities): the
    cost is N times the iterations, which grow with N and towards phi_J, plus for a
    packing the damped-MD compression (``compress_time / dt`` steps, more for stiff
    contacts).  The iterations of one point scatter by a factor of about 1.5-2 from seed
    to seed near jamming, which no model of the parameters can predict.

    Parameters
    ----------
    n_atoms : int
        Spheres.
    k_n : float
        Hertz stiffness [lj pressure] (sets the compression's time step).
    phi : float
        Packing fraction (dimensionless).
    inflation : float, optional
        Inflation [percent]; None for the packing.
    compress_time : float
        Duration of the compression [lj time].
    gamma_n : float
        Normal contact damping [1 / (lj time lj length)].
    """
    from .geometry import auto_timestep

    phi_j = PHI_J_LIMIT - PHI_J_SLOPE * n_atoms ** (-1.0 / 3.0)
    distance = max(phi - phi_j, MIN_DISTANCE_FROM_JAMMING) / 0.02
    i0, n_exponent, phi_exponent = PACK_ITERATIONS if inflation is None else INFLATE_ITERATIONS
    steps = i0 * (n_atoms / 2000.0) ** n_exponent * distance ** -phi_exponent
    if inflation is None:
        steps += compress_time / auto_timestep(k_n, gamma_n)
    return float(n_atoms * steps * ATOM_ITERATION_SECONDS)
