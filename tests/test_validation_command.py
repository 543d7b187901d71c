"""The command recorded in every validation results file is the one that ran, from the repository's root."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))
from common import command_line  # noqa: E402


def test_command_line_is_relative_to_the_repository_and_quoted():
    line = command_line(REPO / "validation" / "coverage.py", ["--runs", "/data/my runs", "--seeds", "3"])
    assert line == "python validation/coverage.py --runs '/data/my runs' --seeds 3"
    assert shlex.split(line)[3] == "/data/my runs"


def test_command_line_without_argv_takes_the_process_arguments(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["validation/gaussian_nulls.py", "--n", "2"])
    assert command_line(REPO / "validation" / "gaussian_nulls.py") == "python validation/gaussian_nulls.py --n 2"


def test_command_line_outside_the_repository_keeps_the_absolute_path(tmp_path):
    script = tmp_path / "elsewhere.py"
    assert command_line(script, []) == f"python {script.resolve()}"


@pytest.mark.parametrize("script", sorted(p.name for p in (REPO / "validation").glob("*.py")
                                          if "\"command\"" in p.read_text()))
def test_every_results_writer_records_its_command_with_the_helper(script):
    # a hand-built command string drifts from what ran (it did: one dropped the script, one the interpreter)
    text = (REPO / "validation" / script).read_text()
    assert "command_line(__file__, argv)" in text
    assert "sys.argv" not in text.replace("sys.argv[1:] if argv is None", "")


def test_a_results_file_records_the_arguments_main_was_given(tmp_path):
    out = tmp_path / "threshold.json"
    subprocess.run([sys.executable, str(REPO / "validation" / "threshold_by_n.py"), "--out", str(out)],
                   cwd=REPO, check=True, capture_output=True)
    import json
    command = json.loads(out.read_text())["command"]
    assert command == f"python validation/threshold_by_n.py --out {out}"


def test_a_file_in_the_repository_is_recorded_relative_to_it(tmp_path):
    from common import shown_path
    assert shown_path(REPO / "validation" / "results" / "seed_scatter_by_n.json") == \
        "validation/results/seed_scatter_by_n.json"
    assert shown_path(tmp_path / "x.json") == str((tmp_path / "x.json").resolve())
