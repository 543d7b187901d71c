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
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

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
    while len(seeds) < n_seeds:
        s = int(rng.integers(1, MAX_SEED))
        if s not in seeds:
            seeds.append(s)
    return seeds


def sweep_seeds(sweep: Mapping[str, Any]) -> list[int]:
    """Seeds of the sweep: the explicit list ``seeds`` plus ``n_seeds`` derived from ``master_seed``."""
    seeds = [int(s) for s in sweep.get("seeds", [])]
    n_seeds = int(sweep.get("n_seeds", 0) or 0)
    if n_seeds:
        seeds += [s for s in derive_seeds(n_seeds, int(sweep.get("master_seed", 1))) if s not in seeds]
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


def read_extra_points(path: str | Path | None) -> pd.DataFrame | None:
    """Read the optional TSV of extra runs (columns ``RUN_KEYS``); None or '' gives None."""
    if not path:
        return None
    return pd.read_csv(path, sep="\t", comment="#")


def protocol_id(simulation: Mapping[str, Any]) -> str:
    """Short fingerprint of the fixed simulation parameters (8 hex digits).

    Runs made with different protocols (tolerances, damping, step limits, ...)
    live in different directories, so changing the protocol never overwrites
    what an earlier protocol computed.
    """
    canonical_json = json.dumps({k: simulation[k] for k in sorted(simulation)}, sort_keys=True)
    return hashlib.sha256(canonical_json.encode()).hexdigest()[:8]
