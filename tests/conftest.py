"""Shared fixtures: one tiny real LAMMPS packing and its inflation, built once per session."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from kappamap.simulate import PackParams, run_inflation, run_packing

def lammps_library():
    """The ``lammps.lammps`` class, with the MPICH library of the ``mpich`` wheel loaded first.

    The ``lmp`` command finds that library itself (lammps/executable.py); the
    Python module needs it on the loader's path, so load it globally here.
    """
    libs = [p for p in metadata.files("mpich") or [] if p.name.startswith("libmpi.so.")]
    for lib in libs:
        ctypes.CDLL(str(lib.locate()), mode=ctypes.RTLD_GLOBAL)
    from lammps import lammps

    return lammps


def installed_lammps_version() -> str:
    """The version LAMMPS prints (e.g. "22 Jul 2025 - Update 4"), from the installed wheel's metadata.

    The wheel's version is year.month.day.update (2025.7.22.4.0), so a test pins no release.
    """
    import datetime

    year, month, day, update = (int(v) for v in metadata.version("lammps").split(".")[:4])
    released = datetime.date(year, month, day)
    text = f"{released.day} {released.strftime('%b')} {released.year}"
    return f"{text} - Update {update}" if update else text


REPO = Path(__file__).resolve().parents[1]
TINY_PACK = dict(n_atoms=400, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=7)


@pytest.fixture(scope="session")
def tiny_pack(tmp_path_factory):
    """(record, directory) of a relaxed 400-sphere packing (k_n = 2000, phi = 0.65)."""
    out = tmp_path_factory.mktemp("pack")
    record = run_packing(PackParams(**TINY_PACK), out, out / "log.lammps")
    return record, out


@pytest.fixture(scope="session")
def tiny_run(tiny_pack, tmp_path_factory):
    """(record, pack directory, run directory) of a 30 % inflation of ``tiny_pack``."""
    pack_record, pack_dir = tiny_pack
    out = tmp_path_factory.mktemp("inflation")
    record = run_inflation(pack_record, 30.0, pack_dir, out, out / "log.lammps")
    return record, pack_dir, out


TINY = REPO / "tests" / "config" / "tiny.yaml"
WORKFLOW_FILES = ("Snakefile", "workflow", "scripts", "config", "envs", "profiles")


def make_copy(path: Path) -> Path:
    """A copy of the workflow (not of results) in ``path``."""
    path.mkdir(parents=True, exist_ok=True)
    for name in WORKFLOW_FILES:
        source = REPO / name
        if source.is_dir():
            shutil.copytree(source, path / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(source, path / name)
    return path


def snakemake(workdir: Path, *args: str, check: bool = True, timeout: float = 900) -> subprocess.CompletedProcess:
    # the local profile, as `make sweep` uses it (nolock, keep-going, rerun-incomplete)
    cmd = [sys.executable, "-m", "snakemake", "--profile", "profiles/local", "--cores", "2", *args]
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}")
    return proc



@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory):
    """Working directory of one complete local run of the tiny sweep."""
    workdir = make_copy(tmp_path_factory.mktemp("sweep"))
    shutil.copy(TINY, workdir / "tiny.yaml")
    snakemake(workdir, "--configfile", "tiny.yaml")
    return workdir
