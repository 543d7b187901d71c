"""The report's error rates come from the committed validation results, through the package's calibration file."""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

from kappamap.report import calibration_table, load_calibration

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from calibration_summary import build  # noqa: E402


def test_package_calibration_is_the_committed_validation_results():
    # fails when a results file was regenerated without `python validation/calibration_summary.py`
    assert load_calibration() == json.loads(json.dumps(build()))


def test_report_states_the_rates_of_the_calibration_it_is_given():
    cal = load_calibration()
    table = calibration_table(cal)
    single = cal["rules"]["single run"]["4000"]["surrogates"]["false_anomalous"]
    joint = cal["rules"]["joint fit"]["42876"]["seed_scatter"]["false_anomalous"]
    assert f"({single['count']} of {single['n']})" in table
    assert f"({joint['count']} of {joint['n']})" in table
    # header; per rule, 6 sizes x 2 kinds of nulls and the new packings' surrogates: one set at
    # N = 2000, 4000, 10000 and 20000, two at 5000, and each case's at 42876
    sizes = sorted(cal["rules"]["single run"], key=int)
    assert sizes == ["2000", "4000", "5000", "10000", "20000", "42876"]
    assert cal["rules"]["joint fit"].keys() == cal["rules"]["single run"].keys()
    assert table.count("<tr>") == 1 + 2 * (6 * 2 + 4 + 2 + 2)
    for n in sizes:  # every size's in-sample rates are in the table
        entry = cal["rules"]["single run"][n]["seed_scatter"]["false_anomalous"]
        assert f"<td>{n}</td>" in table and f"({entry['count']} of {entry['n']})" in table
    for key, case in (("surrogates_new_packings", "soft"), ("surrogates_new_packings_stiff", "stiff")):
        entry = cal["rules"]["single run"]["42876"][key]
        new = entry["false_anomalous"]
        assert f"({new['count']} of {new['n']})" in table and f"new packings of the {case} case" in entry["label"]
    # the numbers follow the data, not the text
    changed = copy.deepcopy(cal)
    changed["rules"]["single run"]["4000"]["surrogates"]["false_anomalous"] = {"count": 7, "n": 100}
    assert "7.0 % (7 of 100)" in calibration_table(changed)
    assert "7.0 % (7 of 100)" not in table
