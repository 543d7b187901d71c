"""The package works when installed without -e: its LAMMPS templates, schemas and calibration are package data."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_wheel_carries_templates_and_schemas_and_runs_from_an_unpacked_copy(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                    "-w", str(tmp_path), str(REPO)], check=True, capture_output=True, text=True)
    (wheel,) = tmp_path.glob("kappamap-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        archive.extractall(tmp_path / "site")
    templates = {p.name for p in (REPO / "src" / "kappamap" / "templates").glob("*.in")}
    schemas = {p.name for p in (REPO / "src" / "kappamap" / "schemas").glob("*.yaml")}
    assert templates and schemas
    assert {f"kappamap/templates/{t}" for t in templates} <= names
    assert {f"kappamap/schemas/{s}" for s in schemas} <= names
    assert "kappamap/data/calibration.json" in names
    # the unpacked wheel, not the source tree, resolves its own data files
    probe = ("import kappamap.config as c, kappamap.sweep as s, kappamap.simulate as m;"
             "print(c.SCHEMA.is_file(), s.EXTRA_POINTS_SCHEMA.is_file(), (m.TEMPLATES / 'pack.in').is_file(),"
             " c.SCHEMA); import kappamap.report as r; print('seed scatter' in r.calibration_table(r.load_calibration()))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin"}).stdout.split()
    assert out[:3] == ["True", "True", "True"], out
    assert str(tmp_path / "site") in out[3]
    assert out[4] == "True", out
