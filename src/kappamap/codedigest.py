"""Fingerprints of the package code that computes a result, for reruns and provenance.

A per-run analysis (``result.json``, ``profile.nc``) or a phase map is only as current
as the code that made it.  :func:`code_digest` hashes the modules of the package
that an entry module imports, directly or through others, found in their source text
(imports inside functions included; a name that merely looks like an import only adds
a module).  Each module enters by name and by its lines without comment-only lines,
blank lines and trailing blanks: a comment does not count, a docstring and any
statement do.  The workflow passes the digest of the analysis to its ``analyse`` rule
and that of the aggregation to ``phase_map`` as a parameter, so that Snakemake's
``params`` trigger reruns them after a change of that code; the records keep it.
Reading the text, not parsing it, keeps this to milliseconds, since Snakemake
computes it at every start (and under SLURM in every job).
"""

from __future__ import annotations

import hashlib
import re
from functools import cache
from importlib import resources
from pathlib import Path

PACKAGE = "kappamap"
PACKAGE_DIR = Path(str(resources.files(PACKAGE)))
"""Directory of the installed package's sources."""

ANALYSIS_ENTRY = ("kappamap.analysis",)
"""Entry module of a per-run analysis (``kappamap analyse``)."""
AGGREGATION_ENTRY = ("kappamap.phasemap", "kappamap.report")
"""Entry modules of the phase map, the summary and the report."""
SIMULATION_PHYSICS_ENTRY = ("kappamap.driver", "kappamap.placement", "kappamap.protocol")
"""Python modules that take part in the physics of a LAMMPS run: the driver, which attaches the
Hertz wall force of FIRE (``kappamap.wall``), the random start (with ``kappamap.geometry``:
radii, masses, wall radius, time step rule) and the values passed to the templates
(``kappamap.protocol``: derived parameters, each protocol's templates, the inflated radius).
Part of the protocol fingerprint (:func:`kappamap.sweep.protocol_id`); the records and checks
of ``kappamap.simulate`` are not."""
PHYSICS_EXCLUDED = (PACKAGE,)
"""Left out of the physics digest: the package's ``__init__`` holds only its version, whose
change alone must not run LAMMPS again."""


def module_path(name: str, package_dir: Path = PACKAGE_DIR) -> Path | None:
    """Source file of the package module ``name`` (``kappamap.x.y``), None if it has none."""
    parts = name.split(".")[1:]
    base = package_dir.joinpath(*parts)
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


_FROM_IMPORT = re.compile(r"^[ \t]*from[ \t]+([.\w]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([^\n]*)", re.M)


def _imported(name: str, source: str, is_package: bool) -> set[str]:
    """Package modules that the source of module ``name`` imports, as absolute names."""
    here = name.split(".") if is_package else name.split(".")[:-1]
    found: set[str] = set()
    for stem, names in _FROM_IMPORT.findall(source):
        level = len(stem) - len(stem.lstrip("."))
        if level:
            rest = stem[level:]
            stem = ".".join(here[:len(here) - level + 1] + ([rest] if rest else []))
        found.add(stem)
        # "from pkg import sub" may name a submodule
        found.update(f"{stem}.{n.split()[0]}" for n in names.strip("()").replace("\n", " ").split(",")
                     if n.split())
    for names in _IMPORT.findall(source):
        found.update(n.split()[0] for n in names.split(",") if n.split())
    return {m for m in found if m == PACKAGE or m.startswith(PACKAGE + ".")}


def code_lines(source: str) -> str:
    """``source`` without comment-only lines (``#``: Python and LAMMPS), blank lines and trailing blanks."""
    lines = (line.rstrip() for line in source.splitlines())
    return "\n".join(line for line in lines if line and not line.lstrip().startswith("#"))


def imported_modules(entries: tuple[str, ...], package_dir: Path = PACKAGE_DIR) -> dict[str, Path]:
    """Every package module that ``entries`` import, directly or through others, with its source.

    Parameters
    ----------
    entries : tuple of str
        Module names, e.g. ``("kappamap.analysis",)``.
    package_dir : Path
        Directory of the package's sources (default: the installed package).

    Returns
    -------
    dict
        Module name -> source file, sorted by name; the entries and every parent
        package (``__init__``) of a module included.
    """
    seen: dict[str, Path] = {}
    todo = list(entries)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = module_path(name, package_dir)
        if path is None:  # a name imported from a module, not a module
            continue
        seen[name] = path
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # importing a.b.c runs a and a.b
        todo.extend(_imported(name, path.read_text(), path.name == "__init__.py"))
    return dict(sorted(seen.items()))


def code_digest(entries: tuple[str, ...], package_dir: Path = PACKAGE_DIR,
                exclude: tuple[str, ...] = ()) -> str:
    """SHA-256 (12 hex digits) of the code that ``entries`` run (:func:`imported_modules`).

    Each module enters by name and by its lines without comment-only lines, blank
    lines and trailing blanks (a comment does not change the digest; a docstring does).
    Modules named in ``exclude`` are left out.
    """
    digest = hashlib.sha256()
    for name, path in imported_modules(entries, package_dir).items():
        if name in exclude:
            continue
        digest.update(f"{name}\n{code_lines(path.read_text())}\n\0".encode())
    return digest.hexdigest()[:12]


@cache
def simulation_physics_digest() -> str:
    """:func:`code_digest` of :data:`SIMULATION_PHYSICS_ENTRY`, for the installed package (computed once)."""
    return code_digest(SIMULATION_PHYSICS_ENTRY, exclude=PHYSICS_EXCLUDED)


@cache
def analysis_digest() -> str:
    """:func:`code_digest` of a per-run analysis, for the installed package (computed once)."""
    return code_digest(ANALYSIS_ENTRY)


@cache
def aggregation_digest() -> str:
    """:func:`code_digest` of the phase map, the summary and the report (computed once)."""
    return code_digest(AGGREGATION_ENTRY)
