"""The replications on new packings (validation/replica.py) state what their files hold."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from calibration_summary import build as calibration_build  # noqa: E402
from replica import CALIBRATION_SET, SIZES, build, rates, real_classes  # noqa: E402

RESULTS = REPO / "validation" / "results"
DOCS = REPO / "docs" / "results"


def test_the_n4000_calibration_set_is_the_one_the_report_quotes():
    # the side of the table that is not new must be the package's own N = 4000 calibration
    cal = calibration_build()["rules"]
    mine = rates(CALIBRATION_SET)
    for rule, key in (("single run", "single_run"), ("joint fit", "joint_fit")):
        for null in ("surrogates", "seed_scatter"):
            assert mine[key][null] == cal[rule]["4000"][null]


@pytest.mark.parametrize("n_atoms", sorted(SIZES))
def test_committed_replica_file_is_what_the_script_reads_now(n_atoms):
    # fails when a results file was regenerated without `python validation/replica.py --n-atoms N`
    committed = json.loads((RESULTS / f"replica_n{n_atoms}.json").read_text())
    assert committed["n_atoms"] == n_atoms
    assert committed["sets"] == json.loads(json.dumps(build(n_atoms)))


@pytest.mark.parametrize("n_atoms", sorted(SIZES))
def test_the_counts_add_up(n_atoms):
    for label, files, folder in SIZES[n_atoms]:
        mine = rates(files, n_atoms=n_atoms)
        single = mine["single_run"]
        assert sum(single["seed_scatter_false_anomalous_by_point"].values()) == \
            single["seed_scatter"]["false_anomalous"]["count"]
        real = real_classes(DOCS / folder, n_atoms)
        cov = json.loads((RESULTS / files["joint_seed_scatter"]).read_text())
        assert cov["n_atoms"] == n_atoms
        # a new set's map is its nulls' runs; the size study's nulls also hold the fixed-P/k_n points
        same = label.startswith("new packings")
        assert (sum(real["single_runs"].values()) == cov["runs"]) if same else \
            (0 < sum(real["single_runs"].values()) <= cov["runs"])
        assert (sum(real["joint_fits"].values()) == len(cov["points"])) if same else \
            (0 < sum(real["joint_fits"].values()) <= len(cov["points"]))
        lo, hi = real["joint_delta_bic_range"]
        assert lo <= hi


def test_the_n4000_replica_is_new_packings_of_the_same_sweep():
    config = (DOCS / "seed-scatter-n4000-replica" / "config.yaml").read_text()
    assert "master_seed: 2026" in config and "damped-md" in config
    cov = json.loads((RESULTS / "coverage_replica_n4000.json").read_text())
    assert cov["runs"] == 96 and len(cov["points"]) == 12
