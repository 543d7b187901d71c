"""Two MPI ranks give an equally valid packing (not a bitwise copy of the serial one)."""

import numpy as np
import pytest

from kappamap.dump import read_dump
from kappamap.lammps import Launcher
from kappamap.simulate import PackParams, run_packing

pytestmark = pytest.mark.lammps


def test_two_ranks_give_a_converged_packing_within_seed_scatter(tmp_path):
    base = dict(n_atoms=600, k_n=2000.0, phi=0.65, drag_ratio=0.0035)
    serial = [run_packing(PackParams(**base, seed=s), tmp_path / f"s{s}", tmp_path / f"s{s}.log")
              for s in (21, 22, 23)]
    parallel = run_packing(PackParams(**base, seed=21), tmp_path / "mpi", tmp_path / "mpi.log",
                           launcher=Launcher(ranks=2, mpi="mpirun"))
    assert parallel["pack"]["mpi_ranks"] == 2 and parallel["pack"]["lammps_procs"] == 2
    assert parallel["pack"]["converged"] and parallel["pack"]["healthy"]
    dump = read_dump(tmp_path / "mpi" / "state.dump")
    assert len(dump.ids) == 600
    assert parallel["derived"]["r_out"] == serial[0]["derived"]["r_out"]
    z = np.array([r["pack"]["contact_number"] for r in serial])
    assert abs(parallel["pack"]["contact_number"] - z.mean()) < max(4 * z.std(ddof=1), 0.05)
    p = np.array([r["pack"]["pressure_wall"] for r in serial])
    assert abs(parallel["pack"]["pressure_wall"] - p.mean()) < max(4 * p.std(ddof=1), 0.05 * p.mean())
    # floating-point order differs between 1 and 2 ranks: same statistics, different packing
    serial_positions = read_dump(tmp_path / "s21" / "state.dump").positions
    assert not np.array_equal(serial_positions, dump.positions)
