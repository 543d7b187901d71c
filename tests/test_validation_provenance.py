"""The validation scripts' provenance marker: the code's commit, ``+dirty`` only when code differs."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _commit_in(repo: Path) -> str:
    code = "import sys; sys.path.insert(0, 'validation'); import common; print(common.git_commit())"
    return subprocess.run([sys.executable, "-c", code], cwd=repo, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_results_files_do_not_mark_the_code_dirty(tmp_path):
    if subprocess.run(["git", "-C", str(REPO), "rev-parse"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--no-hardlinks", str(REPO), str(clone)], check=True)
    # the clone gets this checkout's common.py, committed, so the test checks the code under test
    (clone / "validation" / "common.py").write_text((REPO / "validation" / "common.py").read_text())
    subprocess.run(["git", "-c", "user.name=test", "-c", "user.email=test@example.org", "commit", "-q",
                    "--allow-empty", "-am", "common.py under test"], cwd=clone, check=True)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=clone, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert _commit_in(clone) == head
    results = sorted((clone / "validation" / "results").glob("*.json"))
    results[0].write_text("{}\n")  # an output rewritten by an earlier validation
    assert _commit_in(clone) == head
    (clone / "validation" / "common.py").write_text((clone / "validation" / "common.py").read_text() + "\n# edited\n")
    assert _commit_in(clone) == head + "+dirty"
