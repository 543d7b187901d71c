"""Effective settings of both profiles, parsed by Snakemake's own argument parser.

Snakemake applies ``profiles/default`` as the workflow profile on every call,
and its keys override ``--profile``; the local settings must therefore not
live there, or they leak into SLURM runs.
"""

import pytest
from snakemake.cli import parse_args

from conftest import REPO

SLURM_COMMAND = ["--profile", "profiles/slurm", "--configfile", "config/paper.yaml",
                 "--default-resources", "slurm_account=ACC", "slurm_partition=PART"]


@pytest.fixture(autouse=True)
def in_repo(monkeypatch):
    monkeypatch.chdir(REPO)


def test_no_workflow_profile_is_applied_implicitly():
    assert not (REPO / "profiles" / "default").exists()
    _, args = parse_args(["-n"])
    assert args.cores is None and not args.nolock and not args.keep_going


def test_slurm_profile_settings_are_its_own():
    _, args = parse_args(SLURM_COMMAND)
    assert args.executor == "slurm"
    assert args.latency_wait == 10
    assert args.jobs == 4
    assert not args.nolock  # the local profile's setting must not leak in
    assert args.cores is None  # a ranks: 4 job keeps its 4 threads
    assert args.keep_going and args.rerun_incomplete


def test_local_profile_settings():
    _, args = parse_args(["--profile", "profiles/local"])
    assert args.cores == 2
    assert args.nolock and args.keep_going and args.rerun_incomplete
    assert args.latency_wait == 5
    assert args.executor in (None, "local")


def test_command_line_overrides_the_profile():
    _, args = parse_args(["--profile", "profiles/local", "--cores", "1", "--latency-wait", "30"])
    assert args.cores == 1 and args.latency_wait == 30
