"""Inputs that must not go silently wrong: dumps, r_out, the centre sphere, the CLI's errors,
the extra_points table, the config of `kappamap runs`, the protocol fingerprint, the sweep
size, the directory guard and atomic writes."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from conftest import REPO
from kappamap.codedigest import (PACKAGE_DIR, PHYSICS_EXCLUDED, SIMULATION_PHYSICS_ENTRY, code_digest, imported_modules,
                                 simulation_physics_digest)
from kappamap.dump import DumpError, read_dump, write_dump
from kappamap.files import InputError, atomic_path, json_safe, write_json
from kappamap.profile import profile_dataset, read_profile, write_profile
from kappamap.sweep import (RUN_KEYS, TEMPLATES, derive_seeds, normalise_protocol, protocol_id, read_extra_points,
                            run_table, sweep_seeds, templates_digest, without_step_limits)
from kappamap.workdir import WorkdirBusy, claim_workdir, release_workdir
from test_profile import make_pair

KAPPAMAP = Path(sys.executable).with_name("kappamap")


def kappamap(*args, cwd=None):
    return subprocess.run([str(KAPPAMAP), *map(str, args)], capture_output=True, text=True, cwd=cwd)


def assert_one_line_error(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])


# ---------------------------------------------------------------- dumps

def replace_value(path: Path, atom_id: int, column: str, text: str) -> int:
    """Write ``text`` into one cell of a dump; returns the 1-based line number changed."""
    lines = path.read_text().split("\n")
    columns = next(line for line in lines if line.startswith("ITEM: ATOMS")).split()[2:]
    for n, line in enumerate(lines):
        cells = line.split()
        if len(cells) == len(columns) and not line.startswith("ITEM") and int(cells[0]) == atom_id:
            cells[columns.index(column)] = text
            lines[n] = " ".join(cells)
            path.write_text("\n".join(lines))
            return n + 1
    raise AssertionError("atom not found")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN", "1.5e", "abc"])
def test_non_finite_coordinate_is_refused_with_its_line(tmp_path, bad):
    before, after, _ = make_pair(tmp_path)
    line = replace_value(after, 17, "y", bad)
    with pytest.raises(DumpError, match=f"line {line}, column 'y'"):
        read_dump(after)


def test_cut_last_line_is_refused(tmp_path):
    before, after, _ = make_pair(tmp_path)
    text = after.read_text()
    after.write_text(text[: len(text) - 9])  # cut in the middle of the last number
    with pytest.raises(DumpError, match="last line is cut"):
        read_dump(after)
    # a short line that still ends in a newline
    last = text.rstrip("\n").split("\n")
    last[-1] = " ".join(last[-1].split()[:4])
    after.write_text("\n".join(last) + "\n")
    with pytest.raises(DumpError, match=f"line {len(last)}: 4 values"):
        read_dump(after)


def test_missing_atom_lines_are_refused(tmp_path):
    _, after, _ = make_pair(tmp_path)
    lines = after.read_text().split("\n")
    after.write_text("\n".join(lines[:-6]) + "\n")
    with pytest.raises(DumpError, match="announces 400 atoms"):
        read_dump(after)


def test_multi_frame_dump_gives_the_last_frame_and_says_so(tmp_path):
    before, after, truth = make_pair(tmp_path)
    # a trajectory: the before state as frame 0, the after state as frame 1
    trajectory = tmp_path / "traj.dump"
    trajectory.write_text(before.read_text() + after.read_text())
    d = read_dump(trajectory)
    assert (d.frame, d.n_frames, d.timestep) == (1, 2, 100)
    assert np.array_equal(d.positions, read_dump(after).positions)
    ds = profile_dataset(before, trajectory, r_out=6.0)
    assert (ds.attrs["after_frame"], ds.attrs["after_n_frames"], ds.attrs["after_timestep"]) == (1, 2, 100)
    assert (ds.attrs["before_frame"], ds.attrs["before_n_frames"]) == (0, 1)
    assert np.allclose(ds.d_r, profile_dataset(before, after, r_out=6.0).d_r, equal_nan=True)
    help_text = kappamap("profile", "--help").stdout
    assert "LAST" in help_text and "frame" in help_text


# ---------------------------------------------------------------- r_out and the centre

def test_r_out_that_leaves_particles_outside_is_refused(tmp_path):
    before, after, truth = make_pair(tmp_path)
    outside = int(np.count_nonzero(np.floor(truth["rad"][1:] / 1.0) >= 3))
    with pytest.raises(InputError, match=f"leaves {outside} of 399 particles"):
        profile_dataset(before, after, r_out=3.0)
    proc = kappamap("profile", before, after, "--out", tmp_path / "p.nc", "--r-out", 3.0)
    assert_one_line_error(proc, "r_out = 3", f"{outside} of 399")
    assert not (tmp_path / "p.nc").exists()


def test_inflated_sphere_is_found_by_its_radius(tmp_path):
    before, after, _ = make_pair(tmp_path)
    ds = profile_dataset(before, after, r_out=6.0, centre_id=None)
    assert ds.attrs["centre_id"] == 1 and "radius changed" in ds.attrs["centre_id_source"]
    # the CLI finds it too, and a second changed radius is an error, not a guess
    a = read_dump(after)
    atoms = a.atoms.copy()
    atoms.loc[5, "radius"] = 0.9
    write_dump(tmp_path / "two.dump", atoms, a.box, a.timestep)
    proc = kappamap("profile", before, tmp_path / "two.dump", "--out", tmp_path / "p.nc")
    assert_one_line_error(proc, "2 spheres changed radius (1, 5)")
    ok = kappamap("profile", before, tmp_path / "two.dump", "--out", tmp_path / "p.nc", "--centre-id", 1)
    assert ok.returncode == 0, ok.stderr


def test_inflated_sphere_other_than_id_1(tmp_path):
    before, after, _ = make_pair(tmp_path)
    b, a = read_dump(before), read_dump(after)
    atoms_b, atoms_a = b.atoms.copy(), a.atoms.copy()
    atoms_a.loc[1, "radius"] = atoms_b.loc[1, "radius"]  # id 1 keeps its radius ...
    atoms_a.loc[42, "radius"] = 1.1 * atoms_b.loc[42, "radius"]  # ... id 42 grows
    write_dump(tmp_path / "b.dump", atoms_b, b.box)
    write_dump(tmp_path / "a.dump", atoms_a, a.box)
    out = tmp_path / "p.nc"
    proc = kappamap("profile", tmp_path / "b.dump", tmp_path / "a.dump", "--out", out)
    assert proc.returncode == 0, proc.stderr
    ds = read_profile(out)
    assert ds.attrs["centre_id"] == 42
    assert np.allclose([ds.attrs[f"centre_{c}"] for c in "xyz"], atoms_b.loc[42, ["x", "y", "z"]])


# ---------------------------------------------------------------- CLI errors

@pytest.fixture
def pair(tmp_path):
    before, after, _ = make_pair(tmp_path)
    return before, after


def test_cli_input_errors_are_one_line(tmp_path, pair):
    before, after = pair
    out = tmp_path / "p.nc"
    (tmp_path / "empty.dump").write_text("")
    (tmp_path / "binary.dump").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "adir").mkdir()
    cases = [
        ((tmp_path / "missing.dump", after, "--out", out), ("missing.dump", "does not exist")),
        ((tmp_path / "empty.dump", after, "--out", out), ("empty.dump", "is empty")),
        ((tmp_path / "binary.dump", after, "--out", out), ("binary.dump", "binary")),
        ((tmp_path / "adir", after, "--out", out), ("adir", "directory")),
        ((before, after, "--out", tmp_path / "no" / "such" / "p.nc"), ("no/such", "does not exist")),
        ((before, after, "--out", after), ("would overwrite the input",)),
    ]
    text_before = after.read_text()
    for args, needles in cases:
        assert_one_line_error(kappamap("profile", *args), *needles)
    assert after.read_text() == text_before
    (tmp_path / "short.dump").write_text("ITEM: TIMESTEP\n0\n")
    assert_one_line_error(kappamap("profile", tmp_path / "short.dump", after, "--out", out), "short.dump")
    for args, needles in [((tmp_path / "missing.nc",), ("missing.nc", "does not exist")),
                          ((before,), (before.name, "not a kappamap profile"))]:
        assert_one_line_error(kappamap("fit", *args), *needles)


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sweep:\n  k_n: [2000.0,\n  phi: 0.65\n   - x\n")
    proc = kappamap("runs", "--configfile", bad, cwd=REPO)
    assert_one_line_error(proc, "bad.yaml", "line ", "YAML syntax error")


# ---------------------------------------------------------------- kappamap runs

def test_runs_refuses_a_string_where_a_list_belongs(tmp_path):
    cfg = tmp_path / "string.yaml"
    cfg.write_text('sweep:\n  k_n: "2000"\n')
    proc = kappamap("runs", "--configfile", cfg, cwd=REPO)
    assert_one_line_error(proc, "sweep.k_n", "not of type 'array'")
    assert "k_n~2/" not in proc.stdout


def test_runs_reads_the_config_of_the_working_directory(tmp_path):
    (tmp_path / "config").mkdir()
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["sweep"].update(n_atoms=[777], k_n=[3000.0], phi=[0.66], inflation=[5.0], n_seeds=0, seeds=[3])
    (tmp_path / "config" / "config.yaml").write_text(yaml.safe_dump(config))
    proc = kappamap("runs", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [
        f"results/runs/protocol~{protocol_id(config['simulation'])}/n_atoms~777/k_n~3000/phi~0.6600/"
        "drag_ratio~0.0035/seed~3/inflation~5.00/result.json"]
    elsewhere = kappamap("runs", "--directory", tmp_path, cwd=REPO)
    assert elsewhere.stdout == proc.stdout
    assert_one_line_error(kappamap("runs", cwd=tmp_path / "config"), "config/config.yaml", "--directory")


# ---------------------------------------------------------------- fingerprint

def test_number_types_do_not_change_the_fingerprint():
    sim = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["simulation"]
    as_int = {**sim, "gamma_n": 500, "compress_time": 20}
    as_float_steps = {**sim, "max_steps_pack": 2.0e6}
    assert protocol_id(as_int) == protocol_id(sim) == protocol_id(as_float_steps)
    assert protocol_id({**sim, "gamma_n": 501.0}) != protocol_id(sim)
    assert normalise_protocol(as_int)["gamma_n"] == 500.0 and isinstance(
        normalise_protocol(as_int)["gamma_n"], float)
    assert isinstance(normalise_protocol(as_float_steps)["max_steps_pack"], int)
    # nested blocks follow their own sub-schema (the FIRE settings)
    fire_int = {**sim, "fire": {**sim["fire"], "tmax": 4, "delaystep": 20.0}}
    assert protocol_id(fire_int) == protocol_id(sim)
    assert protocol_id({**sim, "fire": {**sim["fire"], "tmax": 5.0}}) != protocol_id(sim)
    # normalised values hash as written: the config's own numbers, in their schema types (no step limits)
    physics = without_step_limits(sim)
    raw = json.dumps({"simulation": {k: physics[k] for k in sorted(physics)}, "templates": templates_digest(),
                      "physics_code": simulation_physics_digest()}, sort_keys=True)
    assert protocol_id(sim) == hashlib.sha256(raw.encode()).hexdigest()[:8]


def test_a_changed_template_changes_the_fingerprint(tmp_path):
    """A template's commands are part of the protocol: a changed value moves the runs to a new
    directory; a comment, a blank line or trailing blanks do not."""
    sim = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["simulation"]
    copy = tmp_path / "templates"
    shutil.copytree(TEMPLATES, copy)
    assert templates_digest(copy) == templates_digest() and protocol_id(sim, copy) == protocol_id(sim)
    relax = copy / "relax_fire.in"
    text = relax.read_text()
    relax.write_text("# a new comment\n\n" + text.replace("\n", "   \n", 3))
    assert protocol_id(sim, copy) == protocol_id(sim)
    lines = text.splitlines()
    command = next(i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#"))
    lines[command] += " # an inline remark is part of the command line"
    relax.write_text("\n".join(lines) + "\n")
    assert protocol_id(sim, copy) != protocol_id(sim)
    relax.write_text(text)
    (copy / "extra.in").write_text("variable unused equal 1\n")  # a new template counts too
    assert templates_digest(copy) != templates_digest()


def test_the_python_physics_of_a_run_is_part_of_the_fingerprint(tmp_path):
    """The wall force of FIRE, the random start and the values given to the templates are Python:
    a change moves the runs too; a change of the records and checks does not."""
    sim = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["simulation"]
    copy = tmp_path / "kappamap"
    shutil.copytree(PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert set(imported_modules(SIMULATION_PHYSICS_ENTRY, copy)) >= {
        "kappamap.driver", "kappamap.wall", "kappamap.placement", "kappamap.geometry", "kappamap.protocol"}
    assert "kappamap.simulate" not in imported_modules(SIMULATION_PHYSICS_ENTRY, copy)  # records, checks
    digest = code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED)
    assert digest == simulation_physics_digest()
    init = copy / "__init__.py"  # a new version alone runs nothing again
    init.write_text(init.read_text().replace('__version__ = "', '__version__ = "9'))
    assert code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED) == digest
    wall = copy / "wall.py"
    wall.write_text(wall.read_text() + "\nSCALE = 2.0\n")
    changed = code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED)
    assert changed != simulation_physics_digest()
    assert protocol_id(sim, physics_code=changed) != protocol_id(sim)
    assert protocol_id(sim, physics_code=simulation_physics_digest()) == protocol_id(sim)
    wall.write_text(wall.read_text().replace("\nSCALE = 2.0\n", ""))
    assert code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED) == digest
    protocol = copy / "protocol.py"  # which values the templates get: the inflated radius
    text = protocol.read_text()
    assert "return r_before * (1.0 + inflation / 100.0)" in text
    protocol.write_text(text.replace("return r_before * (1.0 + inflation / 100.0)",
                                     "return r_before * (1.0 + inflation / 50.0)"))
    assert code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED) != digest
    protocol.write_text(text)
    simulate = copy / "simulate.py"  # the records and checks
    simulate.write_text(simulate.read_text() + "\nRECORD_FORMAT = 2\n")
    assert code_digest(SIMULATION_PHYSICS_ENTRY, copy, exclude=PHYSICS_EXCLUDED) == digest


# ---------------------------------------------------------------- extra_points

HEADER = "\t".join(RUN_KEYS)


def extra(tmp_path, *rows):
    path = tmp_path / "extra.tsv"
    path.write_text("# extra runs\n" + HEADER + "\n" + "".join("\t".join(map(str, r)) + "\n" for r in rows))
    return path


GOOD = [500, 5000, 0.66, 0.0035, 17, 20]


@pytest.mark.parametrize("column, value, message", [
    ("phi", 2.0, "must be <= 0.74"),
    ("k_n", -5, "must be > 0"),
    ("seed", 0, "must be >= 1"),
    ("inflation", 150, "must be < 100"),
    ("seed", 17.7, "must be an integer"),
    ("n_atoms", "abc", "'abc' is not a number"),
    ("drag_ratio", "nan", "not a finite number"),
])
def test_extra_points_bad_cells_name_line_and_column(tmp_path, column, value, message):
    row = list(GOOD)
    row[RUN_KEYS.index(column)] = value
    path = extra(tmp_path, GOOD, row)
    with pytest.raises(InputError, match=f"line 4, column {column}: .*{message}"):
        read_extra_points(path)


def test_extra_points_good_table_and_bad_columns(tmp_path):
    table = read_extra_points(extra(tmp_path, GOOD, [500, 2000.0, 0.65, 0.0035, "12.0", 10]))
    assert table["seed"].tolist() == [17, 12] and table["seed"].dtype.kind == "i"
    assert len(run_table(dict(n_atoms=[500], k_n=[2000.0], phi=[0.65], inflation=[10.0], drag_ratio=[0.0035],
                              seeds=[12], n_seeds=0), table)) == 2
    path = tmp_path / "cols.tsv"
    path.write_text("n_atoms\tk_n\tphi\tseed\tinflation\tcolour\n")
    with pytest.raises(InputError, match=r"missing \['drag_ratio'\], unknown \['colour'\]"):
        read_extra_points(path)
    path.write_text(HEADER + "\n500 5000 0.66 0.0035 17 20\n")
    with pytest.raises(InputError, match="line 2: 1 cells"):
        read_extra_points(path)


def test_extra_points_schema_matches_the_sweep_schema():
    config = yaml.safe_load((REPO / "src" / "kappamap" / "schemas" / "config.schema.yaml").read_text())
    rows = yaml.safe_load((REPO / "src" / "kappamap" / "schemas" / "extra_points.schema.yaml").read_text())
    sweep = config["properties"]["sweep"]["properties"]
    assert set(rows["properties"]) == set(RUN_KEYS) == set(rows["required"])
    for key, rule in rows["properties"].items():
        items = sweep["seeds" if key == "seed" else key]["items"]
        assert {k: v for k, v in rule.items() if k not in ("description", "unit")} == items, key


# ---------------------------------------------------------------- sweep size

def test_seed_derivation_at_the_schema_maximum_and_the_run_limit():
    seeds = sweep_seeds({"seeds": [5], "n_seeds": 100_000, "master_seed": 2022})
    assert len(seeds) == len(set(seeds)) >= 100_000 and seeds[1:4] == derive_seeds(3, 2022)
    big = dict(n_atoms=[500], k_n=[2000.0], phi=[0.65], inflation=[10.0, 30.0], drag_ratio=[0.0035],
               seeds=[], n_seeds=100_000)
    with pytest.raises(InputError, match="200000 runs .* more than sweep.max_runs = 20000"):
        run_table(big)
    assert len(run_table({**big, "n_seeds": 10})) == 20


# ---------------------------------------------------------------- the directory guard

HOLD = """
import sys, time
from kappamap.workdir import claim_workdir, WorkdirBusy
try:
    claim_workdir(sys.argv[1])
except WorkdirBusy:
    print("busy", flush=True); sys.exit(3)
print("owner", flush=True)
time.sleep(60)
"""


def test_guard_is_exclusive_atomic_and_dies_with_its_owner(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
             for _ in range(7)]
    try:
        first = [p.stdout.readline().strip() for p in procs]
        assert sorted(first) == ["busy"] * 6 + ["owner"], first
        owner = procs[first.index("owner")]
        with pytest.raises(WorkdirBusy, match=f"pid {owner.pid}"):
            claim_workdir(tmp_path)
        owner.send_signal(signal.SIGKILL)
        owner.wait()
        guard = claim_workdir(tmp_path)  # a killed owner leaves no stale guard
        assert guard.read_text().strip() == str(os.getpid())
        assert claim_workdir(tmp_path) == guard  # re-entrant in its owner
        release_workdir(tmp_path)
        again = subprocess.run([sys.executable, "-c", HOLD.replace("time.sleep(60)", ""), str(tmp_path)],
                               capture_output=True, text=True, timeout=60)
        assert again.stdout.strip() == "owner"
    finally:
        for p in procs:
            p.kill()
            p.wait()


# ---------------------------------------------------------------- JSON and atomic writes

def test_json_safe_and_atomic_write_json(tmp_path):
    record = {"a": np.float64("nan"), "b": [np.int64(3), np.inf, 1.5], "c": np.bool_(True),
              "d": np.arange(2, dtype=np.int32), "e": ("x", None)}
    assert json_safe(record) == {"a": None, "b": [3, None, 1.5], "c": True, "d": [0, 1], "e": ["x", None]}
    path = tmp_path / "r.json"
    write_json(path, record)
    assert json.loads(path.read_text())["b"] == [3, None, 1.5]
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert json.loads(path.read_text())["b"] == [3, None, 1.5]  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]  # and no temporary is left


def test_profile_write_is_atomic(tmp_path, pair):
    before, after = pair
    ds = profile_dataset(before, after, r_out=6.0)
    path = tmp_path / "profile.nc"
    write_profile(ds, path)
    good = path.read_bytes()
    broken = ds.copy()
    # xarray fails on this variable after it has opened (and truncated) its target file
    broken["unwritable"] = ("r", np.array([object()] * ds.sizes["r"]))
    with pytest.raises(ValueError):
        write_profile(broken, path)
    assert path.read_bytes() == good
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    with xr.open_dataset(path) as back:
        assert back.attrs["centre_id"] == 1


def test_step_limits_are_not_in_the_fingerprint():
    sim = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["simulation"]
    for changed in ({**sim, "max_steps_pack": 5}, {**sim, "max_steps_inflate": 5},
                    {**sim, "fire": {**sim["fire"], "max_iterations": 5}}):
        assert protocol_id(changed) == protocol_id(sim)
    assert protocol_id({**sim, "check_every": 50}) != protocol_id(sim)  # a setting of the physics


def test_a_finished_relaxation_keeps_its_limits_one_that_reached_them_takes_the_new_ones():
    from dataclasses import asdict, replace

    from kappamap.simulate import PackParams, inflation_limit_kept, limits_kept, stopped_at_limit

    ran = PackParams(n_atoms=500, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=1, max_steps=100)
    now = replace(ran, max_steps=10**6, fire=replace(ran.fire, max_iterations=10**7))
    converged = {"parameters": asdict(ran), "pack": {"converged": True, "stop_reason": "force tolerance"}}
    capped = {"parameters": asdict(ran), "pack": {"converged": False, "stop_reason": "max iterations"}}
    other = {"parameters": asdict(ran), "pack": {"converged": False, "stop_reason": "linesearch alpha is zero"}}
    assert limits_kept(now, converged) == ran and limits_kept(now, other) == ran  # a larger limit: same run
    assert limits_kept(now, capped) == now and limits_kept(now, None) == now and limits_kept(now, {}) == now
    assert stopped_at_limit({"converged": False, "stop_reason": "step limit"})
    assert not stopped_at_limit({"converged": True, "stop_reason": "step limit"})
    run = {"inflation": {"converged": True, "stop_reason": "static force tolerance", "max_steps": 50}}
    assert inflation_limit_kept(10**6, run) == 50
    run["inflation"].update(converged=False, stop_reason="step limit")
    assert inflation_limit_kept(10**6, run) == 10**6 and inflation_limit_kept(7, None) == 7
