"""The single-run threshold scan against N (validation/threshold_by_n.py) agrees with the files it reads."""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from threshold_by_n import build  # noqa: E402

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
