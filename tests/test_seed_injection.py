"""Coverage of the kappa interval against the seed scatter of real runs (a fast version of
validation/coverage.py's second test).

Noise: each of 8 real seeds' shell-mean deviation from the seeds' mean (after each seed's own
classical fit), times sqrt(8/7), used with both signs; truth: a screened profile with the seed's
own d0; errors: that run's own covariance d_r_cov (tests/data, N = 4000, k_n = 2000, phi = 0.65,
+30 %).  The test fails if the coverage or the false-"anomalous" rate drifts out of a band wide
enough for 48 (pairwise dependent) draws.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from kappamap.fit import fit_profile, profile_input
from kappamap.fit.search import shell_basis
from kappamap.models import d0_from_amplitude

DATA = Path(__file__).parent / "data" / "seed_profiles_n4000.json"


@pytest.fixture(scope="module")
def seeds():
    runs = json.loads(DATA.read_text())["runs"]
    out = []
    for run in runs:
        p, _ = profile_input(run["profile"])
        out.append((p, float(run["profile"]["r_out"]), float(run["profile"]["r_in"])))
    return out


def _deviations(seeds):
    e = []
    for p, r_out, r_in in seeds:
        fit = fit_profile(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_in, cov=p.cov, r_spread=p.r_spread)
        e.append(np.asarray(p.d_r) - fit.amplitude_classical * shell_basis(np.asarray(p.r), np.asarray(p.r_spread),
                                                                           0.0, r_out))
    e = np.array(e)
    n = len(e)
    with warnings.catch_warnings():  # shells empty in every seed stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return (e - np.nanmean(e, axis=0)) * math.sqrt(n / (n - 1)), e


def test_interval_covers_injected_kappa_on_seed_scatter(seeds):
    dev, _ = _deviations(seeds)
    covered = fitted = false_anomalous = 0
    for (p, r_out, r_in), d in zip(seeds, dev):
        base = fit_profile(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_in, cov=p.cov, r_spread=p.r_spread)
        d0 = base.amplitude_classical * d0_from_amplitude(1.0, 0.0, r_in, r_out)
        for kappa in (0.0, 0.3, 0.5, 0.8):
            amp = d0 / d0_from_amplitude(1.0, kappa * kappa, r_in, r_out)
            truth = amp * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), kappa * kappa, r_out)
            for sign in (1.0, -1.0):
                fr = fit_profile(p.r, truth + sign * d, p.d_r_sem, p.count, r_out, r_in, cov=p.cov,
                                 r_spread=p.r_spread)
                if kappa == 0:
                    false_anomalous += fr.response == "anomalous"
                elif math.isfinite(fr.kappa_lo) and math.isfinite(fr.kappa_hi):
                    fitted += 1
                    covered += fr.kappa_lo <= kappa <= fr.kappa_hi
    # 48 draws in 24 sign pairs: a coverage of 0.68 lands in 0.45-0.92 with about 99 % probability;
    # errors off by a factor 2 in sigma would give about 0.38 or 0.95
    assert fitted >= 44
    assert 0.45 <= covered / fitted <= 0.92, f"coverage {covered}/{fitted}"
    assert false_anomalous <= 2, f"{false_anomalous} of 16 classical injections called anomalous"


def test_seed_deviations_have_the_stated_scatter(seeds):
    """The error model's stated variance against the seed scatter of these 8 packings, pooled over the
    fitted shells: the ratio is 1 for right errors (sampling sd about 0.15 for ~ 8 x 8 dof)."""
    dev, _ = _deviations(seeds)
    ratios = []
    for (p, r_out, r_in), d in zip(seeds, dev):
        sem = np.asarray(p.d_r_sem)
        r = np.asarray(p.r)
        ok = np.isfinite(d) & np.isfinite(sem) & (sem > 0) & (r >= r_in) & (np.asarray(p.count) >= 10)
        ratios.append(np.mean((d[ok] / sem[ok]) ** 2))
    assert 0.5 <= float(np.mean(ratios)) <= 2.0, ratios


DILATION_DATA = Path(__file__).parent / "data" / "seed_profiles_dilation_n4000.json"


def _joint_null_calls(points, rng, patterns: int, **options) -> tuple[int, int]:
    """Screening calls of joint fits on classical truth plus the seeds' own scatter with random signs."""
    from kappamap.fit import fit_joint

    calls = total = 0
    for seeds in points:
        dev, _ = _deviations(seeds)
        truths = []
        for p, r_out, r_in in seeds:
            base = fit_profile(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_in, cov=p.cov, r_spread=p.r_spread)
            truths.append(base.amplitude_classical * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), 0.0, r_out))
        r_out = float(np.mean([s[1] for s in seeds]))
        r_in = float(np.mean([s[2] for s in seeds]))
        for _ in range(patterns):
            signs = rng.choice([-1.0, 1.0], size=len(seeds))
            inputs = [type(p)(**{**vars(p), "d_r": t + s * d}) for (p, _, _), t, s, d in zip(seeds, truths, signs, dev)]
            fr = fit_joint(inputs, r_out, r_in, **options)
            calls += fr.response in ("anomalous", "fast-decay")
            total += 1
    return calls, total


def test_joint_fit_of_seeds_is_not_fooled_by_their_dilation_scatter():
    """The two points of the N = 4000 seed-scatter sweep whose joint nulls gave the most false screening
    calls (tests/data): 8 real seeds each, their deviations with random signs on a classical truth.
    Without the between-seed dilation variance, the between-seed shell variance and the
    leave-one-seed-out check the joint fit calls most of these nulls screened (18-20 of 24 for three
    random sign sets), the dilation variance or the check alone about half (12-14), the shell
    variance alone 7, all together (the default) 0-3."""
    points = []
    for point in json.loads(DILATION_DATA.read_text())["points"]:
        seeds = []
        for run in point["runs"]:
            p, _ = profile_input(run["profile"])
            seeds.append((p, float(run["profile"]["r_out"]), float(run["profile"]["r_in"])))
        points.append(seeds)
    plain, n = _joint_null_calls(points, np.random.default_rng(7), 12, dilation_scatter_variance=False,
                                 leave_one_seed_out=False, shell_scatter_variance=False)
    default, n = _joint_null_calls(points, np.random.default_rng(7), 12)
    assert plain >= 12, f"{plain} of {n}"
    assert default <= 4, f"{default} of {n}"


def test_joint_subset_nulls_draw_distinct_seeds_of_one_point():
    """validation/coverage.py --joint-subsets: nulls of K seeds drawn from points with more than K,
    each seed once per null, its deviation from the mean of all the point's seeds.  On the two real
    8-seed points (tests/data) the default fit calls none of 24 such 3-seed nulls screened (the bound
    is the full joint nulls' of the test above); without the between-seed variances and the
    leave-one-seed-out check it calls more than 4."""
    sys.path.insert(0, str(Path(__file__).parent.parent / "validation"))
    import coverage as cov  # noqa: E402

    points, inputs_by_point = {}, {}
    for n_point, point in enumerate(json.loads(DILATION_DATA.read_text())["points"]):
        seeds = [(profile_input(run["profile"])[0], float(run["profile"]["r_out"]), float(run["profile"]["r_in"]))
                 for run in point["runs"]]
        dev, _ = _deviations(seeds)
        rows, pairs = [], []
        for (p, r_out, r_in), d, run in zip(seeds, dev, point["runs"]):
            base = fit_profile(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_in, cov=p.cov, r_spread=p.r_spread)
            truth = base.amplitude_classical * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), 0.0, r_out)
            rows.append({"r_out": r_out, "rd": type("R", (), {"r_in": r_in})(), "inflation": run["inflation_percent"],
                         "seed": run["parameters"]["seed"]})
            pairs += [(sign, type(p)(**{**vars(p), "d_r": truth + sign * d})) for sign in (1.0, -1.0)]
        par = point["runs"][0]["parameters"]
        key = tuple((k, par[k]) for k in ("n_atoms", "k_n", "phi", "drag_ratio")) + (
            ("inflation_percent", float(point["runs"][0]["inflation_percent"])),)
        points[key], inputs_by_point[key] = rows, {0.0: pairs}
    first = next(iter(points))
    few = first[:-1] + (("inflation_percent", -1.0),)  # a point with only 3 seeds gives no 3-seed subsets
    points[few], inputs_by_point[few] = points[first][:3], {0.0: inputs_by_point[first][0.0][:6]}
    cov.FIT_OPTIONS = {}
    fits = cov.joint_subset_fits(points, inputs_by_point, 3, 12, np.random.default_rng(11))
    assert len(fits) == 24
    assert all(f["n_seeds"] == 3 and f["n_seeds_point"] == 8 and len(set(f["seeds"])) == 3 for f in fits)
    assert len({tuple(f["seeds"]) for f in fits}) > 6
    calls = sum(f["response"] in ("anomalous", "fast-decay") for f in fits)
    assert calls <= 4, f"{calls} of {len(fits)}"
