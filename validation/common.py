"""Helpers shared by the validation scripts: provenance and JSON output."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _head() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.strip()
        # the results files are outputs, not code: one validation writing them must not mark the next dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)validation/results"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        return out + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


#: read when a script starts (imports this module): the code that runs is the code of that commit,
#: even if the repository moves on while a long validation runs
_HEAD_AT_START = _head()


def git_commit() -> str:
    """The repository's HEAD when the script started, with ``+dirty`` when tracked files differed from it.

    Changes under ``validation/results`` (the scripts' own outputs) do not count.
    """
    return _HEAD_AT_START


def command_line(script: str | Path, argv: list[str] | None = None) -> str:
    """The command that ran a validation script, as typed from the repository's root.

    ``script`` is the script's ``__file__`` (shown relative to the repository when it
    lies inside it), ``argv`` the arguments its ``main`` was given (``sys.argv[1:]`` when
    None, as on the command line); quoted so that the line can be pasted into a shell.
    """
    return shlex.join(["python", shown_path(script), *(sys.argv[1:] if argv is None else argv)])


def shown_path(path: str | Path) -> str:
    """``path`` as a results file records it: relative to the repository when inside it, else absolute."""
    path = Path(path).resolve()
    return str(path.relative_to(REPO) if path.is_relative_to(REPO) else path)


def clean(o: Any) -> Any:
    """``o`` made JSON-ready: NaN/inf to None, numpy scalars to Python, keys to strings."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean(v) for v in o]
    if isinstance(o, np.generic):
        return clean(o.item())
    return o


def write_results(path: Path, payload: dict) -> None:
    """Write a results file (indented JSON), creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(payload), indent=1) + "\n")


def find_runs(root: Path) -> list[Path]:
    """Every run directory under ``root`` with a record (``run.json``) and its final dump.

    The directory layout is not interpreted: runs are grouped by their records
    (:func:`point_of`), never by path names.
    """
    return sorted(p.parent for p in Path(root).rglob("run.json") if (p.parent / "state.dump").exists())


def packing_of(record: dict) -> tuple:
    """Key of a run's packing: every parameter of its record (seed included), sorted by name."""
    return tuple(sorted((k, _hashable(v)) for k, v in record["parameters"].items()))


def point_of(record: dict) -> tuple:
    """Key of a run's parameter point: its packing key without the seed, plus the inflation [%]."""
    return tuple(kv for kv in packing_of(record) if kv[0] != "seed") + (
        ("inflation_percent", float(record["inflation"]["inflation_percent"])),)


#: the coordinates of a point in the results files (the sweep's axes; inflation in %)
POINT_COORDINATES = ("n_atoms", "k_n", "phi", "drag_ratio", "inflation_percent")


def point_coordinates(point: tuple) -> dict:
    """The sweep coordinates of a point key, for results files that are combined by coordinates."""
    d = dict(point)
    return {k: d.get(k) for k in POINT_COORDINATES}


def point_label(point: tuple) -> str:
    """Short label of a point key (N, k_n, phi, drag ratio, inflation)."""
    d = dict(point)
    return (f"N={d.get('n_atoms')},k_n={d.get('k_n'):g},phi={d.get('phi'):g},"
            f"drag_ratio={d.get('drag_ratio'):g},inflation={d.get('inflation_percent'):g}")


def packing_folds(records: list[dict]) -> list[int]:
    """Two-fold split of the packings: within every packing point, alternate seeds by rank.

    Both inflations of one packing share its disorder, so they get the same
    fold.  Returns the fold (0 or 1) of every record.
    """
    groups: dict = {}
    for rec in records:
        base = tuple(kv for kv in packing_of(rec) if kv[0] != "seed")
        groups.setdefault(base, set()).add(rec["parameters"]["seed"])
    rank = {(b, s): i for b, seeds in groups.items() for i, s in enumerate(sorted(seeds))}
    return [rank[(tuple(kv for kv in packing_of(r) if kv[0] != "seed"), r["parameters"]["seed"])] % 2
            for r in records]


def _hashable(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 10)
    if isinstance(v, (list, dict)):
        return json.dumps(v, sort_keys=True)
    return v
