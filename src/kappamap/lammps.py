"""Run the ``lmp`` executable of the ``lammps`` PyPI package and read its log.

The physics lives in the LAMMPS input templates of ``workflow/lammps``; this
module only builds the command line (every ``-var`` value at full precision),
runs it and turns a failure into an exception that carries LAMMPS's own
ERROR line.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

_STAGE = re.compile(r"^kappamap-stage: (\S+)", re.M)
_LOOP = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms", re.M)
_VERSION = re.compile(r"^LAMMPS \((.+)\)", re.M)
_ERROR = re.compile(r"^(ERROR.*)$", re.M)


class LammpsError(RuntimeError):
    """LAMMPS exited with an error; the message holds its ERROR line(s)."""


def format_value(value: object) -> str:
    """A ``-var`` value: floats with the shortest repr that round-trips exactly."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return repr(value)
    return str(value)


@dataclass(frozen=True)
class Launcher:
    """How to start ``lmp``: serial, or on several MPI ranks.

    Attributes
    ----------
    lmp : str
        The LAMMPS executable (``lmp`` from the ``lammps`` PyPI package).
    ranks : int
        Number of MPI ranks.
    mpi : str
        ``"auto"`` (``srun`` inside a SLURM job, else ``mpirun``), ``"mpirun"``
        or ``"srun"``; ignored for one rank, which runs ``lmp`` directly.
    omp_threads : int
        OpenMP threads per rank with the OPENMP package (``-sf omp``); 0 = off.
    """

    lmp: str = field(default_factory=lambda: default_lmp())
    ranks: int = 1
    mpi: str = "auto"
    omp_threads: int = 0

    def prefix(self) -> list[str]:
        """The MPI launcher words that go before ``lmp`` (empty for one rank)."""
        if self.ranks <= 1:
            return []
        mpi = self.mpi
        if mpi == "auto":
            mpi = "srun" if os.environ.get("SLURM_JOB_ID") else "mpirun"
        if mpi == "srun":
            # srun needs the PMI flavour of the MPI library: MPICH of the mpich wheel
            # speaks PMI-2; a cluster may set another through SLURM_MPI_TYPE
            flavour = os.environ.get("SLURM_MPI_TYPE", "pmi2")
            return ["srun", f"--mpi={flavour}", "--ntasks", str(self.ranks)]
        if mpi == "mpirun":
            return [_sibling_or_path("mpirun", self.lmp), "-np", str(self.ranks)]
        raise ValueError(f"unknown MPI launcher {self.mpi!r}")

    def command(self, script: Path, variables: Mapping[str, object], log: Path) -> list[str]:
        """Full command line for ``script`` with ``-var`` settings, logging to ``log``."""
        cmd = [*self.prefix(), self.lmp, "-in", str(script), "-log", str(log),
               "-screen", "none", "-nocite"]
        if self.omp_threads > 0:
            cmd += ["-sf", "omp", "-pk", "omp", str(self.omp_threads)]
        for name, value in variables.items():
            cmd += ["-var", name, format_value(value)]
        return cmd


def default_lmp() -> str:
    """The LAMMPS executable to run.

    The ``lmp`` console script of the ``lammps`` wheel is a Python wrapper that
    adds the ``mpich`` wheel's library directory to ``LD_LIBRARY_PATH`` and then
    starts the binary ``lammps/lmp``; that costs about 0.2 s per start.  We start
    the binary directly (see :func:`lammps_environment`) when the wheel is
    importable, else ``lmp`` next to the running Python, else ``lmp`` from PATH.
    """
    binary = _wheel_binary()
    if binary is not None:
        return str(binary)
    candidate = Path(sys.executable).parent / "lmp"
    return str(candidate) if candidate.exists() else "lmp"


def _wheel_binary() -> Path | None:
    spec = importlib.util.find_spec("lammps")
    if spec is None or not spec.submodule_search_locations:
        return None
    binary = Path(list(spec.submodule_search_locations)[0]) / "lmp"
    return binary if binary.is_file() and os.access(binary, os.X_OK) else None


def lammps_environment() -> dict[str, str]:
    """Environment for the LAMMPS binary: the ``mpich`` wheel's libraries on LD_LIBRARY_PATH.

    The same set-up as the wheel's own ``lmp`` wrapper (lammps/executable.py).
    """
    env = dict(os.environ)
    try:
        lib = next(p for p in metadata.files("mpich") or [] if p.name.startswith("libmpi.so"))
    except (metadata.PackageNotFoundError, StopIteration):
        return env
    mpi_dir = str(Path(lib.locate()).parent)
    current = env.get("LD_LIBRARY_PATH", "")
    env["LD_LIBRARY_PATH"] = f"{current}:{mpi_dir}" if current else mpi_dir
    return env


def _sibling_or_path(program: str, lmp: str) -> str:
    """``program`` from the running Python's bin directory (the venv's MPICH) or next to ``lmp``."""
    lmp_path = shutil.which(lmp)
    for directory in (Path(sys.executable).parent, Path(lmp_path).parent if lmp_path else None):
        if directory is not None and (directory / program).exists():
            return str(directory / program)
    return program


@dataclass(frozen=True)
class StageTiming:
    """One ``run`` of a LAMMPS script: its name, steps and loop time [s]."""

    name: str
    steps: int
    loop_seconds: float
    procs: int


@dataclass(frozen=True)
class LammpsRun:
    """What a finished LAMMPS run reported.

    Attributes
    ----------
    version : str
        LAMMPS version string, e.g. ``22 Jul 2025 - Update 4``.
    stages : dict of str to StageTiming
        Timed runs, keyed by the ``kappamap-stage:`` marker printed before them.
    wall_seconds : float
        Wall time of the whole process [s].
    command : list of str
    """

    version: str
    stages: dict[str, StageTiming]
    wall_seconds: float
    command: list[str] = field(default_factory=list)

    @property
    def loop_seconds(self) -> float:
        """Sum of the loop times of the marked stages [s]."""
        return sum(stage.loop_seconds for stage in self.stages.values())


def parse_log(text: str) -> tuple[str, dict[str, StageTiming]]:
    """Version and per-stage loop timings from a LAMMPS log.

    A stage is the first ``Loop time`` line after a ``kappamap-stage: NAME``
    line that the input script prints before its ``run``.
    """
    match = _VERSION.search(text)
    version = match.group(1).strip() if match else "unknown"
    stages: dict[str, StageTiming] = {}
    markers = [(m.start(), m.group(1)) for m in _STAGE.finditer(text)]
    loops = [(m.start(), m) for m in _LOOP.finditer(text)]
    for start, name in markers:
        following = [m for pos, m in loops if pos > start]
        if following:
            m = following[0]
            stages[name] = StageTiming(name, int(m.group(3)), float(m.group(1)), int(m.group(2)))
    return version, stages


def error_lines(text: str) -> list[str]:
    """The ``ERROR ...`` lines of a LAMMPS log or output."""
    return _ERROR.findall(text)


def run_lammps(launcher: Launcher, script: Path, variables: Mapping[str, object], log: Path,
               cwd: Path | None = None) -> LammpsRun:
    """Run a LAMMPS input script and return what its log reports.

    Raises
    ------
    LammpsError
        If ``lmp`` exits non-zero or prints an ERROR line; the message holds
        LAMMPS's ERROR line(s) and the command.
    """
    cmd = launcher.command(script, variables, log)
    start = time.perf_counter()
    env = lammps_environment()
    # Snakemake exports OMP_NUM_THREADS = the job's threads; LAMMPS would then
    # report ranks x threads "procs" although only -sf omp styles use threads
    env["OMP_NUM_THREADS"] = str(max(1, launcher.omp_threads))
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    text = Path(log).read_text() if Path(log).exists() else ""
    errors = error_lines(text) or error_lines(proc.stdout + proc.stderr)
    if proc.returncode != 0 or errors:
        detail = "\n".join(errors) or (proc.stderr.strip()[-2000:] or f"exit code {proc.returncode}")
        raise LammpsError(f"LAMMPS failed:\n{detail}\ncommand: {shlex.join(cmd)}")
    version, stages = parse_log(text)
    return LammpsRun(version=version, stages=stages, wall_seconds=wall, command=cmd)
