"""validation/protocol_dependence.py on the tiny sweep's real packings (real LAMMPS).

Re-inflating a packing with the workflow's own protocol (FIRE) must give back the workflow's run
bit for bit (a serial LAMMPS run repeats exactly), so every paired difference is 0; with damped
MD each packing gets its own converged run, paired with the workflow's by seed, and both joint
fits cover the same seeds."""

from __future__ import annotations

import json
import sys

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "validation"))
import protocol_dependence as pd  # noqa: E402


def _run(tiny_sweep, tmp_path, protocol: str) -> dict:
    out = tmp_path / f"{protocol}.json"
    pd.main([str(tiny_sweep / "results" / "runs"), "--match", "k_n~2000/", "--inflation", "10",
             "--protocol", protocol, "--jobs", "1", "--work", str(tmp_path / protocol), "--out", str(out)])
    return json.loads(out.read_text())


def test_same_protocol_gives_the_workflows_runs_back_and_damped_md_pairs_by_seed(tiny_sweep, tmp_path):
    same = _run(tiny_sweep, tmp_path, "fire")
    assert [row["seed"] for row in same["seeds"]] == [11, 12]
    for row in same["seeds"]:
        assert row["workflow"]["protocol"] == row["new"]["protocol"] == "fire"
        assert row["new"]["steps"] == row["workflow"]["steps"]
        assert row["new"]["contacts_changed_fraction"] == row["workflow"]["contacts_changed_fraction"]
        assert row["delta_bic_difference"] == 0.0 and row["signed_kappa_difference"] == 0.0
    assert same["joint_fits"]["new"]["delta_bic"] == same["joint_fits"]["workflow"]["delta_bic"]

    damped = _run(tiny_sweep, tmp_path, "damped-md")
    assert damped["new_protocol"] == "damped-md" and damped["workflow_protocol"] == ["fire"]
    for row in damped["seeds"]:
        assert row["new"]["protocol"] == "damped-md" and row["new"]["converged"]
        assert row["new"]["steps"] != row["workflow"]["steps"]  # a different relaxation, not a copy
    assert damped["joint_fits"]["new"]["seeds"] == damped["joint_fits"]["workflow"]["seeds"] == [11, 12]
    assert damped["joint_fits"]["new_paired"] == damped["joint_fits"]["new"]  # every seed usable under both
    assert damped["joint_fits"]["workflow_paired"] == damped["joint_fits"]["workflow"]
    # a rerun reuses the finished runs instead of running LAMMPS again; --seeds keeps only those packings
    again = _run(tiny_sweep, tmp_path, "damped-md")
    assert again["seeds"] == damped["seeds"]
    out = tmp_path / "one.json"
    pd.main([str(tiny_sweep / "results" / "runs"), "--match", "k_n~2000/", "--seeds", "12", "--protocol", "damped-md",
             "--jobs", "1", "--work", str(tmp_path / "damped-md"), "--out", str(out)])
    one = json.loads(out.read_text())
    assert [row["seed"] for row in one["seeds"]] == [12] and one["seeds"][0] == damped["seeds"][1]
    assert one["joint_fits"]["new"]["seeds"] == [12]


def test_no_matching_packing_is_refused_by_name(tiny_sweep, tmp_path):
    with pytest.raises(SystemExit, match="no packing"):
        pd.main([str(tiny_sweep / "results" / "runs"), "--match", "k_n~7/", "--work", str(tmp_path),
                 "--out", str(tmp_path / "x.json")])


def test_a_capped_relaxation_is_continued_from_its_state_when_the_step_limit_is_raised(tiny_sweep, tmp_path):
    """A damped-MD run stopped at its step limit, continued from rest at its own state, ends where the
    uninterrupted run ends (the damped-MD loop restarts from rest anyway); the steps of both parts add up."""
    runs = str(tiny_sweep / "results" / "runs")

    def run(work: str, max_steps: int, *extra: str) -> dict:
        out = tmp_path / f"{work}-{max_steps}.json"
        pd.main([runs, "--match", "k_n~2000/", "--seeds", "11", "--protocol", "damped-md", "--jobs", "1",
                 "--max-steps", str(max_steps), "--work", str(tmp_path / work), "--out", str(out), *extra])
        return json.loads(out.read_text())["seeds"][0]["new"]

    direct = run("direct", 2_000_000)
    assert direct["converged"] and direct["steps_total"] == direct["steps"]
    cap = direct["steps"] // 2
    capped = run("parts", cap)
    assert not capped["converged"] and capped["stop_reason"] == "step limit" and capped["steps_total"] == cap
    resumed = run("parts", 2_000_000)
    assert (tmp_path / "parts" / "seed~11" / "inflation~10.00" / "damped-md+resumed-1" / "result.json").exists()
    assert resumed["converged"] and resumed["steps_total"] == cap + resumed["steps"]
    assert resumed["steps"] < direct["steps"]  # continued from the capped state, not started again
    assert resumed["loop_seconds_total"] > resumed["loop_seconds"]
    assert resumed["segments_total"] >= capped["segments_total"] + 1 >= 2  # each part runs its own segments
    assert resumed["contacts_changed_fraction"] == pytest.approx(direct["contacts_changed_fraction"], abs=0.01)
    assert resumed["signed_kappa"] == pytest.approx(direct["signed_kappa"], abs=0.02)
    figure = tmp_path / "pairs.png"
    assert run("parts", 2_000_000, "--figure", str(figure)) == resumed  # cached: no third part
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resuming_from_another_inflation_is_refused(tiny_sweep, tmp_path):
    from kappamap.simulate import run_inflation

    pack = next((tiny_sweep / "results" / "runs").rglob("k_n~2000*/**/pack/pack.json")).parent
    record = json.loads((pack / "pack.json").read_text())
    other = pack.parent / "inflation~30.00" / "state.dump"
    if not other.exists():
        other = next(pack.parent.glob("inflation~*/state.dump"))
    with pytest.raises(ValueError, match="centre sphere has radius"):
        run_inflation(record, 12.5, pack, tmp_path / "x", tmp_path / "x.log", resume_from=other)
