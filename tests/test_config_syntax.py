"""A YAML syntax error in a config names the file and the line where kappamap can see it first.

Snakemake 9 parses every ``--configfile`` itself while it reads the command line
(``snakemake.settings.types.ConfigSettings``), before the Snakefile runs, and its
message names neither the file nor the line; the second test keeps that
documented limitation honest (config/README.md) and checks the workaround.
"""

from __future__ import annotations

import pytest

from conftest import make_copy, snakemake
from kappamap.cli import main

BROKEN = "sweep:\n  k_n: [2000.0\n  phi: 0.65\n"  # the flow sequence is never closed


@pytest.mark.workflow
def test_a_syntax_error_in_the_base_config_names_the_file_and_line(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    (workdir / "config" / "config.yaml").write_text(BROKEN)
    proc = snakemake(workdir, "-n", check=False, timeout=300)
    assert proc.returncode != 0
    assert "config/config.yaml: line 3" in proc.stdout + proc.stderr


@pytest.mark.workflow
def test_a_syntax_error_in_a_configfile_is_reported_by_snakemake_without_a_line(tmp_path, capsys):
    workdir = make_copy(tmp_path / "wf")
    (workdir / "bad.yaml").write_text(BROKEN)
    proc = snakemake(workdir, "-n", "--configfile", "bad.yaml", check=False, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "not valid JSON or YAML" in text
    # if Snakemake starts naming the line, config/README.md's workaround note is out of date
    assert "line 3" not in text
    # the workaround the docs give: kappamap runs parses the same files and names the line
    assert main(["runs", "-d", str(workdir), "--configfile", str(workdir / "bad.yaml")]) == 2
    assert "bad.yaml: line 3" in capsys.readouterr().err
