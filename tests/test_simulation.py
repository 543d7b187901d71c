"""The simulation stage against the real LAMMPS of the lammps PyPI package."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import installed_lammps_version, lammps_library

from kappamap.contacts import hertz_force, wall_reff
from kappamap.dump import read_dump
from kappamap.lammps import Launcher, LammpsError, parse_log, run_lammps
from kappamap.simulate import TEMPLATES, PackParams, run_inflation, run_packing

pytestmark = pytest.mark.lammps


def two_body_lammps(commands: list[str]):
    lmp = lammps_library()(cmdargs=["-screen", "none", "-log", "none", "-nocite"])
    for c in ["units lj", "atom_style sphere", "boundary f f f", "comm_modify vel yes",
              "region box block -20 20 -20 20 -20 20", "create_box 2 box"] + commands:
        lmp.command(c)
    return lmp


def test_pair_force_is_lammps_hertz_law():
    # two spheres of radii 0.5 and 0.7 overlapping by 0.02: LAMMPS uses sqrt(delta R_eff)
    k_n, delta = 2000.0, 0.02
    lmp = two_body_lammps([
        "create_atoms 1 single 0 0 0", f"create_atoms 2 single {1.2 - delta!r} 0 0",
        "set type 1 diameter 1.0", "set type 2 diameter 1.4", "set group all mass 1.0",
        f"pair_style gran/hertz/history {k_n} 0.0 500.0 0.0 0.0 0", "pair_coeff * *",
        "run 0"])
    fx = lmp.numpy.extract_atom("f")[:, 0].copy()
    lmp.close()
    expected = hertz_force(np.array([delta]), np.array([0.5 * 0.7 / 1.2]), k_n)[0]
    assert fx[1] == pytest.approx(expected, rel=1e-12)
    assert fx[0] == pytest.approx(-expected, rel=1e-12)


def test_concave_wall_force_uses_wall_curvature():
    # one small sphere pressed into the spherical wall: R_eff = a r_out / (r_out - a)
    k_n, r_out, a, delta = 2000.0, 6.0, 0.5, 0.01
    lmp = two_body_lammps([
        f"create_atoms 1 single 0 0 {r_out - a + delta!r}", "set type 1 diameter 1.0",
        "set group all mass 1.0", f"pair_style gran/hertz/history {k_n} 0.0 500.0 0.0 0.0 0",
        "pair_coeff * *", f"region wall sphere 0 0 0 {r_out} side in",
        f"fix wall all wall/gran/region hertz/history {k_n} 0.0 500.0 0.0 0.0 0 region wall contacts",
        "run 0"])
    fz = lmp.numpy.extract_atom("f")[0, 2]
    wall = lmp.numpy.extract_fix("wall", 1, 2)
    lmp.close()
    expected = hertz_force(np.array([delta]), wall_reff(np.array([a]), r_out), k_n)[0]
    assert fz == pytest.approx(-expected, rel=1e-12)
    # the contacts array holds the wall's force on the sphere (the doc says "on the
    # wall"; the pressure uses magnitudes, so the sign does not matter)
    assert wall[0, 3] == pytest.approx(fz, rel=1e-12)
    assert expected != pytest.approx(hertz_force(np.array([delta]), np.array([a]), k_n)[0], rel=1e-3)


def test_packing_converges_with_unit_masses_and_passes_health_check(tiny_pack):
    record, out = tiny_pack
    pack = record["pack"]
    assert pack["converged"] is True
    assert pack["final_max_force"] < 1e-7 and pack["final_ke_per_sphere"] < 1e-14
    assert pack["healthy"] and abs(pack["pressure_ratio_deviation"]) < 1e-6
    assert 0.85 < pack["pressure_ratio"] < 1.0
    assert 5.5 < pack["contact_number"] < 8.0
    assert record["lammps_version"] == installed_lammps_version()
    assert record["parameters"]["seed"] == 7
    dump = read_dump(out / "state.dump")
    assert np.all(dump.column("mass") == 1.0)
    assert np.all(np.isin(dump.column("radius"), [0.5, 0.7]))
    assert dump.atoms.loc[1, ["x", "y", "z"]].tolist() == [0.0, 0.0, 0.0]
    r_out = record["derived"]["r_out"]
    reach = np.linalg.norm(dump.positions, axis=1) + dump.column("radius")
    assert reach.max() < r_out + 0.05


def test_dump_reproduces_positions_lammps_holds(tiny_pack):
    # the packing's data file read back by LAMMPS gives bit-identical positions to the dump
    _, out = tiny_pack
    lmp = lammps_library()(cmdargs=["-screen", "none", "-log", "none", "-nocite"])
    for c in ["units lj", "atom_style sphere", "boundary f f f", "atom_modify map array",
              f"read_data {out / 'state.data'}"]:
        lmp.command(c)
    x = lmp.numpy.extract_atom("x").copy()
    ids = lmp.numpy.extract_atom("id").copy()
    lmp.close()
    dump = read_dump(out / "state.dump")
    order = np.argsort(ids)
    np.testing.assert_array_equal(x[order], dump.positions)


def test_inflation_grows_centre_keeps_mass_and_converges(tiny_run):
    record, pack_dir, out = tiny_run
    infl = record["inflation"]
    assert infl["converged"] and record["converged"]
    after = read_dump(out / "state.dump")
    assert after.atoms.loc[1, "radius"] == pytest.approx(0.65, rel=1e-15)
    assert np.all(after.column("mass") == 1.0)
    assert infl["contacts_broken"] + infl["contacts_made"] == infl["contacts_changed"] > 0
    # the centre stays fixed, the wall stays put
    assert after.atoms.loc[1, ["x", "y", "z"]].tolist() == [0.0, 0.0, 0.0]
    assert infl["pressure_wall"] > record["pack"]["pressure_wall"]


def test_step_limit_gives_converged_false_not_an_error(tiny_pack, tmp_path):
    record, pack_dir = tiny_pack
    result = run_inflation(record, 30.0, pack_dir, tmp_path, tmp_path / "log.lammps", max_steps=200)
    assert result["inflation"]["steps"] == 200
    assert result["inflation"]["converged"] is False and result["converged"] is False


def test_lammps_error_is_raised_with_its_error_line(tmp_path):
    params = PackParams(n_atoms=300, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=1)
    record = {"parameters": {**params.__dict__}, "pack": {"converged": True, "healthy": True}}
    (tmp_path / "pack").mkdir()
    (tmp_path / "pack" / "state.data").write_text("not a data file\n")
    (tmp_path / "pack" / "state.dump").write_text("")
    with pytest.raises((LammpsError, ValueError)):
        run_inflation(record, 10.0, tmp_path / "pack", tmp_path / "out", tmp_path / "log.lammps")
    # straight from the driver: LAMMPS's own ERROR line in the message
    with pytest.raises(LammpsError, match="ERROR"):
        run_lammps(Launcher(), TEMPLATES / "inflate.in", {"data": tmp_path / "pack" / "state.data"},
                   tmp_path / "log2.lammps")


def test_serial_runs_repeat_bit_for_bit(tmp_path):
    params = PackParams(n_atoms=200, k_n=2000.0, phi=0.62, drag_ratio=0.0035, seed=3)
    a = run_packing(params, tmp_path / "a", tmp_path / "a.log")
    b = run_packing(params, tmp_path / "b", tmp_path / "b.log")
    assert a["pack"]["steps"] == b["pack"]["steps"]
    np.testing.assert_array_equal(read_dump(tmp_path / "a" / "state.dump").positions,
                                  read_dump(tmp_path / "b" / "state.dump").positions)


def test_parse_log_stages():
    text = ("LAMMPS (22 Jul 2025 - Update 4)\nkappamap-stage: compress\n"
            "Loop time of 1.5 on 2 procs for 400 steps with 10 atoms\n"
            "kappamap-stage: relax\nLoop time of 2.5 on 2 procs for 900 steps with 10 atoms\n"
            "Loop time of 0.0 on 2 procs for 0 steps with 10 atoms\n")
    version, stages = parse_log(text)
    assert version == "22 Jul 2025 - Update 4"
    assert stages["compress"].steps == 400 and stages["relax"].loop_seconds == 2.5
    assert stages["relax"].procs == 2
