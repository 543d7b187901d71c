"""The tiny sweep through a real SLURM cluster (tests/slurm/start-cluster.sh) with the SLURM profile.

Runs in CI (CI=true) or with KAPPAMAP_TEST_SLURM=1; there a cluster that cannot
start fails the test. Elsewhere it is skipped, because starting the cluster
installs Debian packages as root. The cluster stays up after the test (see the
``cluster`` fixture for why).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shutil
import subprocess
import sys

import pytest
import xarray as xr

from conftest import REPO, TINY, make_copy

pytestmark = pytest.mark.slurm

WANTED = os.environ.get("CI", "").lower() == "true" or os.environ.get("KAPPAMAP_TEST_SLURM") == "1"


@pytest.fixture(scope="module")
def cluster():
    """The test cluster, started if needed and deliberately left running afterwards.

    Stopping it would not restore the machine: ``scontrol`` stays installed, and
    the SLURM executor plugin then waits about 9 s for a controller on import, that
    is in every later ``snakemake`` call, local ones included. A running idle
    cluster costs nothing of the kind; ``tests/slurm/stop-cluster.sh`` stops it.
    """
    if not WANTED:
        pytest.skip("SLURM test cluster not requested (set KAPPAMAP_TEST_SLURM=1; CI always runs it)")
    start = subprocess.run(["bash", str(REPO / "tests" / "slurm" / "start-cluster.sh")], capture_output=True,
                           text=True, timeout=900)
    assert start.returncode == 0, f"SLURM test cluster did not start:\n{start.stdout}\n{start.stderr}"
    # the executor plugin comes with the "slurm" extra, which `make test` installs;
    # when the test was asked for, a missing plugin is an error, not a skip
    import snakemake_executor_plugin_slurm  # noqa: F401

    return True


def test_tiny_sweep_runs_through_slurm_with_mpi(cluster, tmp_path, tiny_sweep):
    workdir = make_copy(tmp_path / "wf")
    shutil.copy(TINY, workdir / "tiny.yaml")
    # two MPI ranks per LAMMPS job, launched by srun inside the SLURM job
    (workdir / "ranks.yaml").write_text("lammps:\n  ranks: 2\n")
    started = (dt.datetime.now() - dt.timedelta(seconds=5)).strftime("%Y-%m-%dT%H:%M:%S")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    proc = subprocess.run(
        [sys.executable, "-m", "snakemake", "--profile", "profiles/slurm", "--configfile", "tiny.yaml",
         "ranks.yaml"], cwd=workdir, capture_output=True, text=True, timeout=1800, env=env)
    assert proc.returncode == 0, proc.stdout[-5000:] + proc.stderr[-8000:]
    accounted = subprocess.run(["sacct", "-a", "-X", "-n", "-P", "-S", started, "--format=JobID,JobName,State"],
                               capture_output=True, text=True, check=True).stdout.split("\n")
    completed = [line for line in accounted if line.endswith("|COMPLETED")]
    # 4 packings + 8 inflations + 8 analyses + phase map + report (rule all runs locally)
    assert len(completed) >= 22, accounted
    logs = list((workdir / ".snakemake" / "slurm_logs").rglob("*.log"))
    assert any("rule_pack" in str(p) for p in logs) and any("rule_inflate" in str(p) for p in logs)
    with xr.open_dataset(workdir / "results" / "phase_map.nc") as slurm_map, \
            xr.open_dataset(tiny_sweep / "results" / "phase_map.nc") as local_map:
        assert dict(slurm_map.sizes) == dict(local_map.sizes)
        assert set(slurm_map.data_vars) == set(local_map.data_vars)
        for name in slurm_map.coords:
            assert list(slurm_map[name].values) == list(local_map[name].values)
        assert (slurm_map.converged.values == 1).all()
    for record in (workdir / "results" / "runs").rglob("run.json"):
        inflation = json.loads(record.read_text())["inflation"]
        assert inflation["mpi_ranks"] == 2 and inflation["lammps_procs"] == 2
