"""The single-run threshold scan against N (validation/threshold_by_n.py) agrees with the files it reads."""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from threshold_by_n import build, held_out_by_point  # noqa: E402

RESULTS = REPO / "validation" / "results"


def test_the_rule_s_own_threshold_gives_the_calibrations_rates():
    sizes = build(RESULTS)
    assert {"4000", "42876"} <= set(sizes)
    for n, size in sizes.items():
        sur_file, seed_file = size["files"]
        sur, seed = (json.loads((RESULTS / f).read_text()) for f in (sur_file, seed_file))
        at_rule = size["scan"][0]
        assert at_rule["delta_bic_threshold"] == size["rule_delta_bic_anomalous"]
        assert at_rule["surrogates_false_anomalous"] == sur["rates"]["classical"]["anomalous"]["rate"]
        assert at_rule["seed_scatter_false_anomalous_count"] == \
            seed["seed_scatter_single"]["classical"]["false_anomalous"]["count"]
        counts = [r["seed_scatter_false_anomalous_count"] for r in size["scan"]
                  if r["seed_scatter_false_anomalous_count"] is not None]
        assert counts == sorted(counts, reverse=True)  # a higher threshold only removes calls
        passing = size["smallest_threshold_both_nulls"]["0.05"]
        if passing is not None:
            row = next(r for r in size["scan"] if r["delta_bic_threshold"] == passing)
            assert row["surrogates_false_anomalous"] <= 0.05 and row["seed_scatter_false_anomalous"] <= 0.05


def test_a_threshold_chosen_without_a_point_is_tested_on_it():
    """Two points: one whose null is called at delta_bic 30, one quiet. Chosen without the loud
    point, the threshold is the lowest (8) and the loud point's call counts; chosen without the
    quiet one, 8 would call 1 of 2 of the loud point's nulls, so the threshold rises above 30."""
    fits = [{"point": "loud", "response": "anomalous", "delta_bic": 30.0},
            {"point": "loud", "response": "quasi-elastic", "delta_bic": -3.0},
            {"point": "quiet", "response": "quasi-elastic", "delta_bic": -2.0},
            {"point": "quiet", "response": "quasi-elastic", "delta_bic": -4.0}]
    out = held_out_by_point(fits, [8.0, 20.0, 40.0], 0.05)
    assert out["by_point"]["loud"] == {"threshold": 8.0, "false_anomalous": 1, "nulls": 2}
    assert out["by_point"]["quiet"] == {"threshold": 40.0, "false_anomalous": 0, "nulls": 2}
    assert (out["false_anomalous"], out["nulls"], out["points_without_threshold"]) == (1, 4, 0)
    assert held_out_by_point(fits, [8.0, 20.0], 0.05)["points_without_threshold"] == 1  # none passes without quiet
