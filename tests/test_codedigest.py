"""Fingerprints of the analysis and aggregation code (kappamap.codedigest)."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from kappamap.codedigest import (AGGREGATION_ENTRY, ANALYSIS_ENTRY, PACKAGE_DIR, analysis_digest,
                                 code_digest, imported_modules)


@pytest.mark.parametrize("entries", [ANALYSIS_ENTRY, AGGREGATION_ENTRY])
def test_the_digest_covers_every_package_module_the_entries_import(entries):
    """The static closure holds every kappamap module that importing the entries loads."""
    code = f"import sys\nfor m in {entries!r}: __import__(m)\nprint(' '.join(sorted(sys.modules)))"
    loaded = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                            text=True).stdout.split()
    package = {m for m in loaded if m == "kappamap" or m.startswith("kappamap.")}
    found = set(imported_modules(entries))
    assert package <= found, package - found
    assert set(entries) <= found


def test_a_statement_changes_the_digest_a_comment_does_not(tmp_path):
    copy = tmp_path / "kappamap"
    shutil.copytree(PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    original = code_digest(ANALYSIS_ENTRY, copy)
    assert original == code_digest(ANALYSIS_ENTRY)
    search = copy / "fit" / "search.py"  # reached only through kappamap.fit's imports
    text = search.read_text()
    search.write_text("# a new comment\n\n" + text.replace("\n", "  \n", 5))
    assert code_digest(ANALYSIS_ENTRY, copy) == original
    assert "DEFAULT_GRID_STEP = 0.1\n" in text
    search.write_text(text.replace("DEFAULT_GRID_STEP = 0.1\n", "DEFAULT_GRID_STEP = 0.2\n"))
    assert code_digest(ANALYSIS_ENTRY, copy) != original
    search.write_text(text)
    # a module the analysis does not import leaves its digest alone
    assert "kappamap.simulate" not in imported_modules(ANALYSIS_ENTRY, copy)
    (copy / "simulate.py").write_text((copy / "simulate.py").read_text() + "\nCHANGED = 1\n")
    assert code_digest(ANALYSIS_ENTRY, copy) == original
    # a new import brings its module in, with an import inside a function and a relative name
    (copy / "extra.py").write_text("VALUE = 1\n")
    analysis = copy / "analysis.py"
    analysis.write_text(analysis.read_text() + "\n\ndef _later():\n    from .extra import VALUE\n    return VALUE\n")
    assert "kappamap.extra" in imported_modules(ANALYSIS_ENTRY, copy)
    with_extra = code_digest(ANALYSIS_ENTRY, copy)
    (copy / "extra.py").write_text("VALUE = 2\n")
    assert code_digest(ANALYSIS_ENTRY, copy) != with_extra


def test_parent_packages_and_from_package_imports_are_followed(tmp_path):
    pkg = tmp_path / "kappamap"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from . import (\n    leaf,\n)\n")
    (pkg / "sub" / "leaf.py").write_text("import kappamap.other as o\n")
    (pkg / "other.py").write_text("X = 1\n")
    (pkg / "entry.py").write_text("from kappamap.sub import leaf\n")
    found = imported_modules(("kappamap.entry",), pkg)
    assert list(found) == ["kappamap", "kappamap.entry", "kappamap.other", "kappamap.sub", "kappamap.sub.leaf"]


def test_records_of_other_analysis_code_are_named_and_refused():
    """A map holds one analysis code: records with another digest, or none, are stale."""
    from kappamap.phasemap import StaleAnalysisError, require_current_analyses, stale_analyses

    digest = analysis_digest()
    records = [{"analysis_digest": digest, "run_dir": "a"}, {"analysis_digest": "0" * 12, "run_dir": "b"},
               {"run_dir": "c"}, {"analysis_digest": digest}]
    assert stale_analyses(records, digest) == [("b", "0" * 12), ("c", "not recorded")]
    require_current_analyses([records[0], records[3]])  # the installed code's digest by default
    with pytest.raises(StaleAnalysisError, match=r"2 of 4 run records .* for example b \(analysis code 0{12}\)"):
        require_current_analyses(records)
