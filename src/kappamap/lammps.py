"""Run LAMMPS input templates and read the log.

The physics lives in the LAMMPS input templates of ``kappamap/templates``; this
module only builds the command line (every ``-var`` value at full precision),
runs it and turns a failure into an exception that carries LAMMPS's own
ERROR line.  The templates run in one process of :mod:`kappamap.driver`, which
drives LAMMPS through its Python module (needed for the FIRE protocol's wall
callback), on one rank or under ``mpirun``/``srun``.
"""

from __future__ import annotations

import ctypes
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

_STAGE = re.compile(r"^kappamap-stage: (\S+)", re.M)
_LOOP = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms", re.M)
_VERSION = re.compile(r"^LAMMPS \((.+)\)", re.M)
_ERROR = re.compile(r"^(ERROR.*)$", re.M)
_STOP = re.compile(r"^\s*Stopping criterion = (.+?)\s*$", re.M)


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
    """How to start the LAMMPS driver: serial, or on several MPI ranks.

    Attributes
    ----------
    python : str
        The Python that runs :mod:`kappamap.driver` (with the ``lammps`` package).
    ranks : int
        Number of MPI ranks.
    mpi : str
        ``"auto"`` (``srun`` inside a SLURM job, else ``mpirun``), ``"mpirun"``
        or ``"srun"``; ignored for one rank, which runs the driver directly.
    omp_threads : int
        OpenMP threads per rank with the OPENMP package (``-sf omp``); 0 = off.
    """

    python: str = sys.executable
    ranks: int = 1
    mpi: str = "auto"
    omp_threads: int = 0

    def prefix(self) -> list[str]:
        """The MPI launcher words that go before the driver (empty for one rank)."""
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
            return [_sibling_or_path("mpirun", self.python), "-np", str(self.ranks)]
        raise ValueError(f"unknown MPI launcher {self.mpi!r}")

    def command(self, scripts: Sequence[Path], variables: Mapping[str, object], log: Path,
                expect_atoms: int, r_out: float, k_n: float) -> list[str]:
        """Command line of :mod:`kappamap.driver` running ``scripts`` in order, logging to ``log``.

        ``expect_atoms`` is checked after every script; ``r_out`` [lj length] and
        ``k_n`` [lj pressure] define the wall of the FIRE protocol's callback.
        """
        cmd = [*self.prefix(), self.python, "-m", "kappamap.driver", "--log", str(log),
               "--expect-atoms", str(int(expect_atoms)), "--r-out", format_value(float(r_out)),
               "--k-n", format_value(float(k_n))]
        for name, value in variables.items():
            cmd += ["-var", name, format_value(value)]
        cmd += [str(s) for s in scripts]
        if self.omp_threads > 0:
            cmd += ["--lammps-args", "-sf", "omp", "-pk", "omp", str(self.omp_threads)]
        return cmd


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


def _sibling_or_path(program: str, python: str) -> str:
    """``program`` from the running Python's bin directory (the venv's MPICH) or next to ``python``."""
    python_path = shutil.which(python)
    for directory in (Path(sys.executable).parent, Path(python_path).parent if python_path else None):
        if directory is not None and (directory / program).exists():
            return str(directory / program)
    return program


@dataclass(frozen=True)
class StageTiming:
    """One stage of a LAMMPS script: its name, steps, loop time [s], procs, stop reason and segments.

    ``segments`` counts the stage's runs (or minimisations) that took at least one step: for
    damped MD the segments between its restarts from rest.
    """

    name: str
    steps: int
    loop_seconds: float
    procs: int
    stop_reason: str = ""
    segments: int = 0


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

    A stage runs from a ``kappamap-stage: NAME`` line, which the input script
    prints before its ``run`` or ``minimize``, to the next such line; its steps
    and loop seconds are the sums over the ``Loop time`` lines in between (a
    damped-MD relaxation is several runs; ``segments`` counts those with steps), and
    its stop reason is the last ``Stopping criterion`` line of a ``minimize`` in it
    ("" for MD).
    """
    match = _VERSION.search(text)
    version = match.group(1).strip() if match else "unknown"
    stages: dict[str, StageTiming] = {}
    markers = [(m.start(), m.group(1)) for m in _STAGE.finditer(text)]
    loops = [(m.start(), m) for m in _LOOP.finditer(text)]
    stops = [(m.start(), m.group(1)) for m in _STOP.finditer(text)]
    for k, (start, name) in enumerate(markers):
        end = markers[k + 1][0] if k + 1 < len(markers) else len(text)
        inside = [m for pos, m in loops if start < pos < end]
        if inside:
            reasons = [reason for pos, reason in stops if start < pos < end]
            stages[name] = StageTiming(name, sum(int(m.group(3)) for m in inside),
                                       sum(float(m.group(1)) for m in inside),
                                       int(inside[0].group(2)), reasons[-1] if reasons else "",
                                       sum(int(m.group(3)) > 0 for m in inside))
    return version, stages


def error_lines(text: str) -> list[str]:
    """The ``ERROR ...`` lines of a LAMMPS log or output."""
    return _ERROR.findall(text)


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """In a child process before it runs: end it (SIGTERM) when the process that started it ends.

    Without this a LAMMPS run whose Python parent is killed goes on alone and can later write
    into a directory that a new run of the same job is using.  Linux only (prctl); elsewhere
    nothing is done.  Used as ``preexec_fn``: the process that starts LAMMPS has no other threads.
    """
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the parent ended before the request took effect
        os._exit(1)


def run_lammps(launcher: Launcher, scripts: Sequence[Path], variables: Mapping[str, object], log: Path,
               expect_atoms: int, r_out: float, k_n: float, cwd: Path | None = None) -> LammpsRun:
    """Run LAMMPS input scripts in order in one LAMMPS instance and return what its log reports.

    Parameters
    ----------
    launcher : Launcher
    scripts : sequence of Path
        Templates, executed in order (see :mod:`kappamap.driver`).
    variables : mapping
        ``-var`` values.
    log : Path
        The LAMMPS log.
    expect_atoms : int
        Atoms LAMMPS must hold after every script; a shortfall is an error.
    r_out, k_n : float
        Wall radius [lj length] and Hertz stiffness [lj pressure] of the FIRE wall callback.

    Raises
    ------
    LammpsError
        If LAMMPS exits non-zero, prints an ERROR line or loses atoms; the
        message holds the ERROR line(s) and the command.
    """
    cmd = launcher.command(scripts, variables, log, expect_atoms, r_out, k_n)
    start = time.perf_counter()
    env = lammps_environment()
    # Snakemake exports OMP_NUM_THREADS = the job's threads; LAMMPS would then
    # report ranks x threads "procs" although only -sf omp styles use threads
    env["OMP_NUM_THREADS"] = str(max(1, launcher.omp_threads))
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, preexec_fn=die_with_parent)
    wall = time.perf_counter() - start
    text = Path(log).read_text() if Path(log).exists() else ""
    errors = error_lines(text) or error_lines(proc.stdout + proc.stderr)
    if proc.returncode != 0 or errors:
        detail = "\n".join(errors) or (proc.stderr.strip()[-2000:] or f"exit code {proc.returncode}")
        raise LammpsError(f"LAMMPS failed:\n{detail}\ncommand: {shlex.join(cmd)}")
    version, stages = parse_log(text)
    return LammpsRun(version=version, stages=stages, wall_seconds=wall, command=cmd)
