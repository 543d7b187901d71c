"""The simulation stage against the real LAMMPS of the lammps PyPI package."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import installed_lammps_version, lammps_library

import yaml
from snakemake.utils import validate

from conftest import REPO

from kappamap.contacts import hertz_force, wall_reff
from kappamap.driver import attach_wall
from kappamap.dump import read_dump
from kappamap.lammps import Launcher, LammpsError, format_value, parse_log, run_lammps
from kappamap.placement import FILL_MARGIN, random_placement
from kappamap.simulate import TEMPLATES, FireSettings, PackParams, run_inflation, run_packing
from kappamap.phasemap import exclusion_reason
from kappamap.codedigest import simulation_physics_digest
from kappamap.sweep import templates_digest
from kappamap.wall import hertz_wall_forces

VDFMAX_STOP = "max iterations with v.f negative"
"""LAMMPS's stopping criterion of a FIRE run stopped by vdfmax."""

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
    assert record["protocol"] == record["parameters"]["protocol"] == pack["protocol"] == "fire"
    assert pack["converged"] is True and pack["stop_reason"] == "force tolerance"
    assert pack["final_max_force"] < 1e-7
    # the recorded force is the static one, recomputed at rest from the dump's positions
    dump = read_dump(out / "state.dump")
    forces = dump.atoms[["fx", "fy", "fz"]].to_numpy()[dump.ids != 1]
    assert np.linalg.norm(forces, axis=1).max() == pytest.approx(pack["final_max_force"], rel=1e-9)
    assert np.all(dump.atoms[["vx", "vy", "vz"]].to_numpy() == 0.0)
    assert pack["pressure_over_k_n"] == pytest.approx(pack["pressure_wall"] / 2000.0, rel=1e-15)
    assert pack["excess_contact_number"] == pytest.approx(pack["contact_number"] - 6.0, abs=1e-15)
    assert pack["healthy"] and abs(pack["pressure_ratio_deviation"]) < 1e-6
    assert 0.85 < pack["pressure_ratio"] < 1.0
    assert 5.5 < pack["contact_number"] < 8.0
    assert record["lammps_version"] == installed_lammps_version()
    assert record["parameters"]["seed"] == 7
    assert pack["templates_digest"] == templates_digest(TEMPLATES)  # the LAMMPS inputs that made it
    assert pack["physics_code_digest"] == simulation_physics_digest()
    dump = read_dump(out / "state.dump")
    assert np.all(dump.column("mass") == 1.0)
    assert np.all(np.isin(dump.column("radius"), [0.5, 0.7]))
    assert dump.atoms.loc[1, ["x", "y", "z"]].tolist() == [0.0, 0.0, 0.0]
    r_out = record["derived"]["r_out"]
    reach = np.linalg.norm(dump.positions, axis=1) + dump.column("radius")
    assert reach.max() < r_out + 0.1
    # every wall force in the dump is the Hertz law of that sphere's overlap
    overlap = np.clip(reach - r_out, 0.0, None)
    wall = np.linalg.norm(dump.atoms[["f_wall[2]", "f_wall[3]", "f_wall[4]"]].to_numpy(), axis=1)
    expected = hertz_force(overlap, wall_reff(dump.column("radius"), r_out), 2000.0)
    assert (overlap > 0).sum() > 20
    np.testing.assert_allclose(wall, expected, rtol=1e-9, atol=1e-12)


def test_a_packing_below_jamming_is_flagged_not_jammed(tiny_pack, tmp_path):
    """phi = 0.55 is far below phi_J (about 0.60 at N = 1000): FIRE ends with the spheres barely
    touching, at a wall pressure below what forces at the tolerance could hold up."""
    from kappamap.simulate import JAMMING_PRESSURE_FACTOR, jamming_check

    jammed_record, _ = tiny_pack
    assert jammed_record["pack"]["jammed"] is True
    params = PackParams(**{**jammed_record["parameters"], "phi": 0.55})
    pack = run_packing(params, tmp_path, tmp_path / "log.lammps")["pack"]
    assert pack["converged"] is True and pack["jammed"] is False
    residual = params.force_tolerance / 1.0**2  # force tolerance over a small diameter squared
    assert pack["pressure_wall"] < JAMMING_PRESSURE_FACTOR * residual
    assert jammed_record["pack"]["pressure_wall"] > 1e3 * JAMMING_PRESSURE_FACTOR * residual
    assert jamming_check(1.0, float("nan"), 1e-7) is False  # every sphere a rattler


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
    assert infl["templates_digest"] == record["pack"]["templates_digest"] == templates_digest(TEMPLATES)
    after = read_dump(out / "state.dump")
    assert after.atoms.loc[1, "radius"] == pytest.approx(0.65, rel=1e-15)
    assert np.all(after.column("mass") == 1.0)
    assert infl["contacts_broken"] + infl["contacts_made"] == infl["contacts_changed"] > 0
    # the centre stays fixed, the wall stays put
    assert after.atoms.loc[1, ["x", "y", "z"]].tolist() == [0.0, 0.0, 0.0]
    # the grown centre presses on more neighbours than before (the wall pressure may
    # drop: the inflation can set off rearrangements that release stress)
    from kappamap.contacts import contact_network
    r_out = record["derived"]["r_out"]
    before = read_dump(pack_dir / "state.dump")
    centre_contacts = [(contact_network(d.positions, d.column("radius"), r_out).pairs == 0).any(axis=1).sum()
                       for d in (before, after)]  # dump rows are sorted by id: row 0 is the centre
    assert centre_contacts[1] > centre_contacts[0]


def test_md_step_limit_gives_converged_false_not_an_error(tiny_pack, tmp_path):
    record, pack_dir = tiny_pack
    record = {**record, "parameters": {**record["parameters"], "protocol": "damped-md"}}
    result = run_inflation(record, 30.0, pack_dir, tmp_path, tmp_path / "log.lammps", max_steps=200)
    assert result["inflation"]["steps"] == 200 and result["inflation"]["stop_reason"] == "step limit"
    assert result["inflation"]["converged"] is False and result["converged"] is False
    assert result["inflation"]["final_max_force"] > 1e-7


def test_fire_iteration_limit_records_lammps_reason_and_not_converged(tiny_pack, tmp_path):
    record, pack_dir = tiny_pack
    fire = {**record["parameters"]["fire"], "max_iterations": 50}
    record = {**record, "parameters": {**record["parameters"], "fire": fire}}
    result = run_inflation(record, 30.0, pack_dir, tmp_path, tmp_path / "log.lammps")
    infl = result["inflation"]
    assert infl["stop_reason"] == "max iterations" and infl["steps"] == 50
    assert infl["converged"] is False and result["converged"] is False
    assert infl["final_max_force"] > 1e-7
    # the inflation's own limit (the workflow's --max-iterations) overrides the packing's
    again = run_inflation(record, 30.0, pack_dir, tmp_path / "own", tmp_path / "own.lammps", max_iterations=40)
    assert again["inflation"]["steps"] == again["inflation"]["max_steps"] == 40
    assert again["inflation"]["stop_reason"] == "max iterations"
    assert again["parameters"]["fire"]["max_iterations"] == 50  # the packing's record is not changed


def test_fire_vdfmax_stop_records_lammps_reason_and_not_converged(tiny_pack, tmp_path):
    """vdfmax = 1 stops FIRE at its second consecutive iteration with P(t) = v.f <= 0.  The
    first iteration always has v = 0; the largest step (timestep_factor 2, dmax 1 lj length,
    the schema's upper bounds) overshoots after a +30 % inflation, so the second has P < 0."""
    record, pack_dir = tiny_pack
    fire = {**record["parameters"]["fire"], "vdfmax": 1, "timestep_factor": 2.0, "dmax": 1.0}
    record = {**record, "parameters": {**record["parameters"], "fire": fire}}
    result = run_inflation(record, 30.0, pack_dir, tmp_path, tmp_path / "log.lammps")
    infl = result["inflation"]
    assert infl["stop_reason"] == VDFMAX_STOP, infl["stop_reason"]
    assert 0 < infl["steps"] < fire["max_iterations"]
    assert infl["converged"] is False and result["converged"] is False
    assert infl["final_max_force"] > 1e-7
    assert "not converged" in exclusion_reason({**result, "fit": {}})


def test_damped_md_converges_on_static_forces(tiny_pack, tmp_path):
    # the same compressed start relaxed by damped MD: static force and kinetic energy both below tolerance
    record, _ = tiny_pack
    params = PackParams(**{**record["parameters"], "protocol": "damped-md"})
    md = run_packing(params, tmp_path, tmp_path / "log.lammps")
    pack = md["pack"]
    assert md["protocol"] == "damped-md" and pack["converged"] and pack["healthy"]
    assert pack["final_max_force"] < 1e-7 and pack["final_ke_per_sphere"] < 1e-14
    assert pack["stop_reason"] == "static force tolerance"
    assert 1 <= pack["segments"] <= pack["steps"] / 100  # each segment runs at least one check interval
    assert pack["compress_steps"] == record["pack"]["compress_steps"]
    # same start, same model, different minimisers: a nearby but distinct state
    assert abs(pack["pressure_over_k_n"] / record["pack"]["pressure_over_k_n"] - 1) < 0.1
    assert abs(pack["contact_number"] - record["pack"]["contact_number"]) < 0.5


def test_fire_wall_callback_equals_gran_hertz_and_wall_gran_region(tiny_pack, tmp_path):
    # forces FIRE minimises (gamma_n = 0 pairs + fix external wall) against the model's
    # (gran/hertz/history + wall/gran/region) at rest, on a relaxed packing whose centre
    # is inflated by 30 %: large forces, many wall contacts
    record, pack_dir = tiny_pack
    p = PackParams(**record["parameters"])
    variables = {"data": pack_dir / "state.data", "inflated_diameter": 1.3, "k_n": p.k_n,
                 "gamma_n": p.gamma_n, "gamma_drag": p.gamma_drag, "dt": p.dt, "thermo_every": 1000,
                 "r_out": p.r_out, "kappamap_dir": TEMPLATES, "fire_dt": p.fire_dt, "fire_tmax": 4.0, "fire_dmax": 0.1,
                 "fire_delaystep": 20, "fire_vdfmax": 1000, "fire_integrator": "eulerimplicit"}
    args = ["-screen", "none", "-log", "none", "-nocite"]
    for name, value in variables.items():
        args += ["-var", name, format_value(value if not isinstance(value, type(TEMPLATES)) else str(value))]
    lmp = lammps_library()(cmdargs=args)
    lmp.file(str(TEMPLATES / "inflate.in"))
    lmp.command("velocity all set 0.0 0.0 0.0")
    lmp.command("run 0 post no")
    model = lmp.numpy.extract_atom("f")[:p.n_atoms].copy()
    wall_model = lmp.numpy.extract_fix("wall", 1, 2)[:p.n_atoms, 1:4].copy()
    ids_model = lmp.numpy.extract_atom("id")[:p.n_atoms].copy()
    lmp.file(str(TEMPLATES / "fire_wall.in"))
    attach_wall(lmp, p.r_out, p.k_n)
    lmp.command("velocity all set 0.0 0.0 0.0")
    lmp.command("run 0 post no")
    fire = lmp.numpy.extract_atom("f")[:p.n_atoms].copy()
    ids_fire = lmp.numpy.extract_atom("id")[:p.n_atoms].copy()
    lmp.close()
    model, wall_model = model[np.argsort(ids_model)], wall_model[np.argsort(ids_model)]
    fire = fire[np.argsort(ids_fire)]
    touching = np.linalg.norm(wall_model, axis=1) > 0
    assert touching.sum() > 20 and np.abs(model).max() > 10.0
    scale = np.abs(model[1:]).max()
    np.testing.assert_allclose(fire[1:], model[1:], rtol=0, atol=1e-13 * scale)
    np.testing.assert_array_equal(fire[0], 0.0)  # the centre is held


def test_wall_force_law_closed_form():
    # one sphere at r = r_out - a + delta along a random direction; one not touching
    r_out, k_n, a, delta = 6.0, 2000.0, 0.7, 0.03
    direction = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    positions = np.array([direction * (r_out - a + delta), [0.0, 0.0, 0.0]])
    forces = hertz_wall_forces(positions, np.array([a, 0.5]), r_out, k_n)
    expected = k_n * delta * math.sqrt(delta * a * r_out / (r_out - a))
    np.testing.assert_allclose(forces[0], -expected * direction, rtol=1e-13)
    np.testing.assert_array_equal(forces[1], 0.0)


@pytest.mark.parametrize("n_atoms", [500, 3001])
def test_placement_places_exactly_n_without_overlap(n_atoms):
    p = PackParams(n_atoms=n_atoms, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=5)
    positions, radii = random_placement(n_atoms, p.r_start, p.seed)
    assert positions.shape == (n_atoms, 3)
    assert (radii == 0.7).sum() == n_atoms // 2 and radii[0] == 0.5
    np.testing.assert_array_equal(positions[0], 0.0)
    d = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    gap = d - radii[:, None] - radii[None, :]
    np.fill_diagonal(gap, 1.0)
    assert gap.min() >= 0.0
    assert np.linalg.norm(positions, axis=1).max() <= p.r_start - FILL_MARGIN
    again, _ = random_placement(n_atoms, p.r_start, p.seed)
    np.testing.assert_array_equal(positions, again)


def test_placement_that_cannot_fit_fails_loudly():
    with pytest.raises(RuntimeError, match="could not place"):
        random_placement(200, 3.0, 1)


def test_packing_of_500_has_500_atoms(tmp_path):
    # create_atoms random ... overlap lost one sphere at N = 500; the placement must not
    params = PackParams(n_atoms=500, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=11,
                        fire=FireSettings(max_iterations=10))
    run_packing(params, tmp_path, tmp_path / "log.lammps")
    assert len(read_dump(tmp_path / "state.dump").ids) == 500


def test_atom_shortfall_fails_the_run_loudly(tiny_pack, tmp_path):
    record, pack_dir = tiny_pack
    p = PackParams(**record["parameters"])
    with pytest.raises(LammpsError, match=f"holds {p.n_atoms} atoms after inflate.in, expected {p.n_atoms + 1}"):
        run_lammps(Launcher(), [TEMPLATES / "inflate.in"],
                   {"data": pack_dir / "state.data", "inflated_diameter": 1.0, "k_n": p.k_n,
                    "gamma_n": p.gamma_n, "gamma_drag": 0.0, "dt": p.dt, "thermo_every": 100,
                    "r_out": p.r_out, "kappamap_dir": TEMPLATES},
                   tmp_path / "log.lammps", expect_atoms=p.n_atoms + 1, r_out=p.r_out, k_n=p.k_n)
    assert "ERROR: kappamap: LAMMPS holds" in (tmp_path / "log.lammps").read_text()


SCHEMA_PATH = str(REPO / "src" / "kappamap" / "schemas" / "config.schema.yaml")


def test_pack_params_from_validated_config():
    config = {"simulation": {"protocol": "damped-md", "fire": {"tmax": 3.0}, "max_steps_pack": 99}}
    validate(config, SCHEMA_PATH, set_default=True)
    point = {"n_atoms": 800, "k_n": 2.0e4, "phi": 0.66, "drag_ratio": 0.01, "seed": 4}
    p = PackParams.from_config(point, config["simulation"])
    assert (p.n_atoms, p.k_n, p.phi, p.drag_ratio, p.seed) == (800, 2.0e4, 0.66, 0.01, 4)
    assert p.protocol == "damped-md" and p.max_steps == 99 and p.gamma_n == 500.0
    assert p.fire == FireSettings(tmax=3.0)
    # the record's parameters rebuild the same object (run_inflation does this)
    from dataclasses import asdict
    assert PackParams(**asdict(p)) == p


@pytest.mark.parametrize("bad", [{"protocol": "fire2"}, {"fire": {"tmax": 0.5}}, {"fire": {"integrator": "rk4"}},
                                 {"fire": {"vdfmax": 0}}, {"fire": {"unknown": 1}}])
def test_schema_rejects_bad_protocol_settings(bad):
    with pytest.raises(Exception) as error:
        validate({"simulation": dict(bad)}, SCHEMA_PATH, set_default=True)
    key = next(iter(bad["fire"])) if "fire" in bad else "protocol"
    assert key in str(error.value)


def test_pack_params_rejects_unknown_protocol():
    with pytest.raises(ValueError, match="protocol"):
        PackParams(n_atoms=300, k_n=2000.0, phi=0.65, drag_ratio=0.0, seed=1, protocol="steepest")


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
        run_lammps(Launcher(), [TEMPLATES / "inflate.in"], {"data": tmp_path / "pack" / "state.data"},
                   tmp_path / "log2.lammps", expect_atoms=300, r_out=params.r_out, k_n=params.k_n)


@pytest.mark.parametrize("protocol", ["fire", "damped-md"])
def test_serial_runs_repeat_bit_for_bit(tmp_path, protocol):
    params = PackParams(n_atoms=200, k_n=2000.0, phi=0.62, drag_ratio=0.0035, seed=3, protocol=protocol)
    a = run_packing(params, tmp_path / "a", tmp_path / "a.log")
    b = run_packing(params, tmp_path / "b", tmp_path / "b.log")
    assert a["pack"]["steps"] == b["pack"]["steps"]
    np.testing.assert_array_equal(read_dump(tmp_path / "a" / "state.dump").positions,
                                  read_dump(tmp_path / "b" / "state.dump").positions)


def test_parse_log_stages():
    text = ("LAMMPS (22 Jul 2025 - Update 4)\nkappamap-stage: compress\n"
            "Loop time of 1.5 on 2 procs for 400 steps with 10 atoms\n"
            "kappamap-stage: relax\nLoop time of 2.5 on 2 procs for 900 steps with 10 atoms\n"
            "Loop time of 0.0 on 2 procs for 0 steps with 10 atoms\n"
            "Loop time of 0.5 on 2 procs for 100 steps with 10 atoms\n"
            "  Stopping criterion = max iterations\n"
            "kappamap-stage: report\nLoop time of 0.25 on 2 procs for 0 steps with 10 atoms\n")
    version, stages = parse_log(text)
    assert version == "22 Jul 2025 - Update 4"
    assert stages["compress"].steps == 400 and stages["compress"].stop_reason == ""
    # a stage sums its runs (damped MD restarts from rest) up to the next marker
    assert stages["relax"].steps == 1000 and stages["relax"].loop_seconds == 3.0
    assert stages["relax"].procs == 2 and stages["relax"].stop_reason == "max iterations"
    assert stages["relax"].segments == 2 and stages["compress"].segments == 1  # the 0-step static check is none
    assert stages["report"].steps == 0 and stages["report"].segments == 0


def test_a_child_started_like_lammps_ends_when_its_parent_is_killed(tmp_path):
    """LAMMPS is started with die_with_parent: killing the Python process that started it (SIGKILL,
    so no handler runs) must not leave it running (real processes; LAMMPS itself is not needed)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", (
        "import subprocess, sys, time\n"
        "from kappamap.lammps import die_with_parent\n"
        "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'], preexec_fn=die_with_parent)\n"
        f"open({str(pid_file)!r}, 'w').write(str(child.pid))\n"
        "time.sleep(120)\n")])
    deadline = time.monotonic() + 30
    while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(pid_file.read_text())
    os.kill(child, 0)  # running
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
            # an ended child of an ended parent is a zombie until init reaps it
            if Path(f"/proc/{child}/stat").read_text().split(")")[-1].split()[0] == "Z":
                break
        except (ProcessLookupError, FileNotFoundError):
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the child outlived its killed parent")


def test_killing_the_python_that_runs_lammps_ends_lammps(tmp_path):
    """The real path: a damped-MD packing that cannot converge (tolerances 0) runs in a Python process;
    that process is killed with SIGKILL; its LAMMPS process (kappamap.driver) must end too."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    log = tmp_path / "log.lammps"
    parent = subprocess.Popen([sys.executable, "-c", (
        "from pathlib import Path\n"
        "from kappamap.simulate import PackParams, run_packing\n"
        "p = PackParams(n_atoms=200, k_n=2000.0, phi=0.62, drag_ratio=0.0035, seed=3, protocol='damped-md',\n"
        "               force_tolerance=0.0, ke_tolerance=0.0, max_steps=10**9)\n"
        f"run_packing(p, Path({str(tmp_path / 'out')!r}), Path({str(log)!r}))\n")])

    def drivers() -> list[int]:
        found = []
        for entry in Path("/proc").iterdir():
            try:
                cmdline = (entry / "cmdline").read_bytes().split(b"\0")
            except (OSError, ValueError):
                continue
            if b"kappamap.driver" in cmdline and str(log).encode() in cmdline:
                found.append(int(entry.name))
        return found

    deadline = time.monotonic() + 60
    while not (log.exists() and "kappamap-stage: relax" in log.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert drivers(), "LAMMPS did not start"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 15
    while drivers() and time.monotonic() < deadline:
        time.sleep(0.1)
    left = drivers()
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, "LAMMPS outlived the Python process that started it"
