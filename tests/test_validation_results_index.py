"""validation/results/README.md lists every results file, so each number in the docs can be traced."""

from __future__ import annotations

import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "validation" / "results"


def _patterns(text: str) -> list[re.Pattern[str]]:
    """File patterns of the index's first column: `<N>` is a size, `*` anything, `.log` the row's stem."""
    out = []
    for line in text.splitlines():
        if not line.startswith("| `"):
            continue
        stem = ""
        for token in re.findall(r"`([^`]+)`", line.split("|")[1]):
            if token.startswith("."):
                name = stem + token
            else:
                name, stem = token, token.rsplit(".", 1)[0]
            out.append(re.compile(re.escape(name).replace("<N>", r"\d+").replace(r"\*", ".*") + "$"))
    return out


def test_every_results_file_is_in_the_index():
    patterns = _patterns((RESULTS / "README.md").read_text())
    assert len(patterns) > 20
    files = sorted(p.name for p in RESULTS.iterdir() if p.is_file() and p.name != "README.md")
    missing = [f for f in files if not any(p.match(f) for p in patterns)]
    assert not missing, f"not listed in validation/results/README.md: {missing}"


def test_index_rows_name_existing_files():
    patterns = _patterns((RESULTS / "README.md").read_text())
    files = [p.name for p in RESULTS.iterdir() if p.is_file()]
    unused = [p.pattern for p in patterns if not any(p.match(f) for f in files)]
    assert not unused, f"index entries without a file: {unused}"
