"""`kappamap pack`, `kappamap inflate`, `kappamap analyse`: the workflow's per-run steps on real LAMMPS.

Each step must write what the package function it calls writes (serial LAMMPS runs
repeat bit for bit), log to --log, and fail with its reason and status 1.
"""

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from conftest import TINY_PACK, installed_lammps_version
from kappamap.analysis import analyse_run
from kappamap.cli import JsonOption
from kappamap.files import json_safe
from kappamap.simulate import PackParams

pytestmark = pytest.mark.lammps

KAPPAMAP = Path(sys.executable).with_name("kappamap")


def kappamap(*args, check=True):
    proc = subprocess.run([str(KAPPAMAP), *map(str, args)], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"kappamap {args[0]} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def deterministic(record):
    """The record as JSON stores it, without wall-clock times (everything else repeats bit for bit)."""
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if "seconds" not in k}
        return value

    return strip(json.loads(json.dumps(json_safe(record))))


@pytest.fixture(scope="module")
def cli_pack(tmp_path_factory):
    """Directory of `kappamap pack` run on the parameters of conftest's tiny_pack."""
    out = tmp_path_factory.mktemp("cli_pack")
    parameters = str(JsonOption(asdict(PackParams(**TINY_PACK))))
    kappamap("pack", parameters, "--record", out / "pack.json", "--log", out / "pack.log")
    return out


@pytest.fixture(scope="module")
def cli_run(cli_pack, tmp_path_factory):
    """Directory of `kappamap inflate --inflation 30` of ``cli_pack`` (as conftest's tiny_run)."""
    out = tmp_path_factory.mktemp("cli_run")
    kappamap("inflate", cli_pack / "pack.json", "--inflation", 30, "--record", out / "run.json",
             "--log", out / "inflate.log")
    return out


def test_pack_writes_the_packing_of_run_packing(cli_pack, tiny_pack):
    record, _ = tiny_pack
    made = json.loads((cli_pack / "pack.json").read_text())
    assert deterministic(made) == deterministic(record)
    assert made["lammps_version"] == installed_lammps_version()
    assert made["parameters"]["seed"] == TINY_PACK["seed"]
    for name in ("state.dump", "state.data", "log.lammps"):
        assert (cli_pack / name).stat().st_size > 0, name
    log = (cli_pack / "pack.log").read_text()
    assert "packing PackParams(" in log and "relaxation:" in log


def test_inflate_writes_the_run_of_run_inflation(cli_run, tiny_run):
    record, _, run_dir = tiny_run
    made = json.loads((cli_run / "run.json").read_text())
    assert deterministic(made) == deterministic(record)
    assert (cli_run / "state.dump").read_text() == (run_dir / "state.dump").read_text()
    assert "inflating by 30.0 percent on 1 rank(s)" in (cli_run / "inflate.log").read_text()


def test_analyse_writes_the_result_of_analyse_run(cli_pack, cli_run, tmp_path):
    options = {"shell_width": 0.8, "d2min_cutoff": 2.0}
    record = json.loads((cli_run / "run.json").read_text())
    direct = analyse_run(record, cli_pack / "state.dump", cli_run / "state.dump", tmp_path / "direct.nc",
                         tmp_path / "direct.png", **options)
    kappamap("analyse", cli_run / "run.json", "--before", cli_pack / "state.dump", "--after",
             cli_run / "state.dump", "--profile", tmp_path / "profile.nc", "--figure", tmp_path / "profile.png",
             "--result", tmp_path / "result.json", "--analysis", str(JsonOption(options)),
             "--log", tmp_path / "analyse.log")
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["fit"] == deterministic(direct["fit"])
    assert result["profile"]["shell_width"] == 0.8
    assert result["parameters"] == record["parameters"] and result["lammps_version"] == record["lammps_version"]
    assert (tmp_path / "profile.nc").stat().st_size > 0 and (tmp_path / "profile.png").stat().st_size > 0
    assert f"response {result['fit']['response']}" in (tmp_path / "analyse.log").read_text()


def test_failed_lammps_run_fails_with_its_reason(cli_pack, tmp_path):
    broken = tmp_path / "pack"
    broken.mkdir()
    for name in ("pack.json", "state.dump"):
        (broken / name).write_bytes((cli_pack / name).read_bytes())
    (broken / "state.data").write_text("this is not a LAMMPS data file\n")
    out = tmp_path / "run"
    out.mkdir()
    proc = kappamap("inflate", broken / "pack.json", "--inflation", 10, "--record", out / "run.json",
                    "--log", out / "inflate.log", check=False)
    assert proc.returncode == 1
    assert proc.stderr.startswith("kappamap inflate: failed: LammpsError: LAMMPS failed:")
    assert "ERROR" in proc.stderr and f"(traceback in {out / 'inflate.log'})" in proc.stderr
    log = (out / "inflate.log").read_text()
    assert "Traceback (most recent call last)" in log and "ERROR" in log
    assert not (out / "run.json").exists()


@pytest.mark.parametrize("args, message", [
    (["pack", "[1, 2]", "--record", "{tmp}/pack.json"], "parameters: not a JSON object, got list"),
    (["pack", "{\"n_atoms\": 400", "--record", "{tmp}/pack.json"], "parameters: not a JSON object (Expecting"),
    (["pack", json.dumps({**TINY_PACK, "colour": 1}), "--record", "{tmp}/pack.json"],
     "parameters: PackParams.__init__() got an unexpected keyword argument 'colour'"),
    (["pack", json.dumps({**TINY_PACK, "protocol": "sgd"}), "--record", "{tmp}/pack.json"],
     "parameters: protocol must be one of"),
    (["pack", json.dumps(TINY_PACK), "--record", "{tmp}/missing/pack.json"], "output directory"),
    (["pack", json.dumps(TINY_PACK), "--record", "{tmp}/pack.json", "--ranks", "0"], "--ranks 0: must be at least 1"),
    (["inflate", "{tmp}/none.json", "--inflation", "10", "--record", "{tmp}/run.json"],
     "none.json: packing record does not exist"),
    (["inflate", "{tmp}/empty.json", "--inflation", "10", "--record", "{tmp}/run.json"],
     "empty.json: not a packing record of 'kappamap pack'"),
    (["analyse", "{tmp}/empty.json", "--before", "b", "--after", "a", "--profile", "p.nc", "--figure", "f.png",
      "--result", "r.json", "--analysis", '{"shell_widht": 1}'], "--analysis: unknown option(s) shell_widht"),
])
def test_bad_input_gives_one_line_and_status_2(tmp_path, args, message):
    (tmp_path / "empty.json").write_text("{}\n")
    proc = kappamap(*(a.replace("{tmp}", str(tmp_path)) for a in args), check=False)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr, proc.stderr
    assert f"kappamap {args[0]}: error:" in proc.stderr


def test_json_option_formats_as_json_and_records_as_a_dict():
    value = {"shell_width": 1.0, "r_min": None, "radii": "physical", "fire": {"tmax": 4.0}}
    option = JsonOption(value)
    assert json.loads(str(option)) == value
    assert json.loads(f"{option}") == value
    assert repr(option) == repr(value)  # Snakemake's params fingerprint: no rerun
    with pytest.raises(ValueError):
        str(JsonOption({"x": float("nan")}))


def test_rules_find_the_console_script_of_snakemakes_python(monkeypatch):
    import os
    import shutil

    from kappamap.cli import put_console_script_on_path

    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    put_console_script_on_path()
    put_console_script_on_path()
    assert shutil.which("kappamap") == str(KAPPAMAP)
    assert os.environ["PATH"] == f"{KAPPAMAP.parent}:/usr/bin:/bin"
