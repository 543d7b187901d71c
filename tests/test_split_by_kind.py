"""validation/split_by_kind.py: the split of a point's seeds by their contact changes, and the joint
fits of each side, on the real seed noise of tests/data (N = 4000, k_n = 2000, phi = 0.65, +30 %).

Four seeds get a classical truth and four a screened one (kappa = 0.8 per lj length), each plus its
own real deviation from the seeds' mean; the contact changes mark which is which.  The split must
find the two groups, the screened side must be called anomalous with the truth in its interval, and
the classical side quasi-elastic."""

from __future__ import annotations

import copy
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from conftest import REPO
from kappamap.fit import fit_profile, profile_input
from kappamap.fit.search import shell_basis
from kappamap.models import d0_from_amplitude

sys.path.insert(0, str(REPO / "validation"))
import split_by_kind as sbk  # noqa: E402

DATA = Path(__file__).parent / "data" / "seed_profiles_n4000.json"
KAPPA = 0.8


def test_split_is_at_the_largest_ratio_of_consecutive_fractions():
    least, most, gap = sbk.split_at_largest_gap(np.array([0.15, 0.01, 0.18, 0.012, 0.16]))
    assert sorted(least.tolist()) == [1, 3] and sorted(most.tolist()) == [0, 2, 4]
    assert math.isclose(gap, 0.15 / 0.012)
    least, most, gap = sbk.split_at_largest_gap(np.array([0.1, 0.1]))  # no gap: still two sides
    assert len(least) == 1 and len(most) == 1 and gap == 1.0


def _records() -> list[dict]:
    runs = json.loads(DATA.read_text())["runs"]
    inputs = [profile_input(run["profile"])[0] for run in runs]
    residuals, truths = [], []
    for run, p in zip(runs, inputs):
        r_out, r_in = float(run["profile"]["r_out"]), float(run["profile"]["r_in"])
        fit = fit_profile(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_in, cov=p.cov, r_spread=p.r_spread)
        classical = fit.amplitude_classical * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), 0.0, r_out)
        residuals.append(np.asarray(p.d_r) - classical)
        d0 = fit.amplitude_classical * d0_from_amplitude(1.0, 0.0, r_in, r_out)
        screened = (d0 / d0_from_amplitude(1.0, KAPPA**2, r_in, r_out)
                    * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), KAPPA**2, r_out))
        truths.append((classical, screened))
    n = len(runs)
    with warnings.catch_warnings():  # shells empty in every seed stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        deviations = (np.array(residuals) - np.nanmean(residuals, axis=0)) * math.sqrt(n / (n - 1))
    records = []
    for i, (run, (classical, screened), dev) in enumerate(zip(runs, truths, deviations)):
        rearranged = i % 2 == 1  # seeds 2, 4, 6, 8: many contacts changed, screened truth
        profile = copy.deepcopy(run["profile"])
        profile["d_r"] = ((screened if rearranged else classical) + dev).tolist()
        records.append({"parameters": {**run["parameters"], "seed": i + 1},
                        "inflation": {"inflation_percent": run["inflation_percent"],
                                      "contacts_changed_fraction": (0.15 + 0.01 * i) if rearranged else
                                      (0.01 + 0.001 * i)},
                        "profile": profile, "run_dir": f"/nonexistent/run{i}"})
    return records


def test_each_kind_is_fitted_on_its_own_seeds():
    row = sbk.split_point(_records())
    assert row["least"]["seeds"] == [1, 3, 5, 7] and row["most"]["seeds"] == [2, 4, 6, 8]
    assert math.isclose(row["gap"], 0.16 / 0.016)  # seed 2 (0.16) over seed 7 (0.016)
    most, least = row["most"], row["least"]
    assert most["response"] == "anomalous" and most["kappa_lo"] <= KAPPA <= most["kappa_hi"], most
    assert least["response"] == "quasi-elastic", least
    assert row["all"]["n_seeds_used"] == 8


def test_every_subset_of_real_seeds_is_fitted():
    """C(8, 3) = 56 subsets of the 8 seeds; the subsets of the 4 screened seeds alone are called anomalous."""
    members = _records()
    out = sbk.subset_classes(members, [3, 8])  # 8: not below the seed count, so skipped
    assert list(out) == ["3"] and out["3"]["subsets"] == 56
    assert sum(out["3"]["responses"].values()) == 56
    assert out["3"]["responses"].get("anomalous", 0) >= 4  # the C(4, 3) all-screened subsets at least
    assert out["3"]["largest_delta_bic"] > 8
    strong = out["3"]["strong_evidence"]  # every subset past the threshold is listed with its class
    assert len(strong) >= 4 and all(x["delta_bic"] > 8 for x in strong)
    assert sum(x["response"] == "anomalous" for x in strong) == out["3"]["responses"]["anomalous"]
    # a refused call is undetermined and its reason says why; an anomalous subset was refused by nothing
    refused = [x for x in strong if x["refused_by"]]
    assert all(x["refused_by"] in ("seeds-disagree", "leave-one-seed-out") and x["response"] == "undetermined"
               and ("only with seed" in x["reason"] or "disagree on kappa" in x["reason"]) for x in refused)
    assert all(x["refused_by"] == "" for x in strong if x["response"] == "anomalous")
