"""The N = 4000 replication on new packings (validation/replica.py) states what its files hold."""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from calibration_summary import build as calibration_build  # noqa: E402
from replica import CALIBRATION_SET, REPLICA_SET, rates, real_classes  # noqa: E402

RESULTS = REPO / "validation" / "results"
DOCS = REPO / "docs" / "results"


def test_the_calibration_set_is_the_one_the_report_quotes():
    # the side of the table that is not new must be the package's own N = 4000 calibration
    cal = calibration_build()["rules"]
    mine = rates(CALIBRATION_SET)
    assert mine["single_run"]["surrogates"] == cal["single run"]["4000"]["surrogates"]
    assert mine["single_run"]["seed_scatter"] == cal["single run"]["4000"]["seed_scatter"]
    assert mine["joint_fit"]["surrogates"] == cal["joint fit"]["4000"]["surrogates"]
    assert mine["joint_fit"]["seed_scatter"] == cal["joint fit"]["4000"]["seed_scatter"]


def test_the_false_calls_by_point_add_up_to_the_single_run_count():
    for files in (CALIBRATION_SET, REPLICA_SET):
        single = rates(files)["single_run"]
        assert sum(single["seed_scatter_false_anomalous_by_point"].values()) == \
            single["seed_scatter"]["false_anomalous"]["count"]


def test_real_classes_count_every_run_and_point():
    for folder in ("seed-scatter-n4000", "seed-scatter-n4000-replica"):
        real = real_classes(DOCS / folder)
        assert sum(real["single_runs"].values()) == 96
        assert sum(real["joint_fits"].values()) == 12
        lo, hi = real["joint_delta_bic_range"]
        assert lo <= hi


def test_committed_replica_file_is_what_the_script_reads_now():
    # fails when a results file was regenerated without `python validation/replica.py`
    committed = json.loads((RESULTS / "replica_n4000.json").read_text())["sets"]
    new, old = (committed[k] for k in ("new packings (master seed 2026)", "calibration set (master seed 2022)"))
    for got, files, folder in ((new, REPLICA_SET, "seed-scatter-n4000-replica"),
                               (old, CALIBRATION_SET, "seed-scatter-n4000")):
        want = json.loads(json.dumps({**rates(files), "real": real_classes(DOCS / folder)}))
        assert {k: got[k] for k in want} == want


def test_the_replica_is_new_packings_of_the_same_sweep():
    cov = json.loads((RESULTS / REPLICA_SET["joint_seed_scatter"]).read_text())
    assert cov["n_atoms"] == 4000 and cov["runs"] == 96 and len(cov["points"]) == 12
    config = (DOCS / "seed-scatter-n4000-replica" / "config.yaml").read_text()
    assert "master_seed: 2026" in config and "damped-md" in config
