"""validation/calibrate.py: the surrogates' cleaning degree is the one whose noise matches the seeds'."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from calibrate import choose_l_remove, match_score, parse_l_remove  # noqa: E402


def test_match_score_is_the_median_ratio_beyond_the_first_shell():
    # shell 0-1 (never fitted) and non-finite shells do not count
    assert match_score([40.0, 0.5, 1.0, 2.0, math.nan]) == 1.0
    assert math.isnan(match_score([3.0, math.nan]))


@pytest.mark.parametrize("scores, chosen", [
    ({2: 1.13, 3: 0.59, 4: 0.42}, 2),   # surrogates a little noisier than the seeds with l <= 2 removed
    ({2: 2.2, 3: 0.89, 4: 0.5}, 3),     # much noisier: the l = 3 patterns must go too
    ({2: 0.7, 3: 0.4}, 2),              # too quiet already: the smallest degree tried
    ({2: math.nan, 3: 1.3}, 3),         # a candidate without a score is never chosen
    ({3: 5.0}, 3),                      # one candidate is used as given
])
def test_choose_l_remove_takes_the_ratio_closest_to_one_on_a_log_scale(scores, chosen):
    assert choose_l_remove(scores) == chosen


def test_parse_l_remove():
    assert parse_l_remove("auto") == (2, 3, 4)
    assert parse_l_remove("3") == (3,)
    assert parse_l_remove(2) == (2,)
    assert parse_l_remove("2,3") == (2, 3)
    with pytest.raises(ValueError, match="l-remove"):
        parse_l_remove("0")


# --- ``--l-remove match``: the cleaning computed without random draws -------------------------

from kappamap.models import classical_basis  # noqa: E402
from kappamap.profile import RadialDisplacement  # noqa: E402
from kappamap.shellnoise import real_harmonics  # noqa: E402
from kappamap.surrogates import classical_truth, clean_residual, surrogate  # noqa: E402

import numpy as np  # noqa: E402

from calibrate import choose_cleaning, flip_variance_terms, shell_means  # noqa: E402

R_OUT = 8.0


def synthetic_run(seed: int, l3_power: float = 0.02) -> dict:
    """A packing-like run: classical response plus low-l angular patterns and particle noise (lj length)."""
    rng = np.random.default_rng(seed)
    n = 6000
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = 1.2 + (R_OUT - 1.2) * rng.random(n) ** (1 / 3)
    y = real_harmonics(u, 3)
    # coherent patterns of degree 1-3 with a smooth radial envelope, as the packings' residuals have
    coef = rng.standard_normal(16) * np.r_[0, [0.02] * 3, [0.02] * 5, [l3_power] * 7]
    d_r = 0.01 * classical_basis(r, R_OUT) + (y @ coef) * np.exp(-r / 4) + 0.01 * rng.standard_normal(n)
    rel = u * r[:, None]
    rd = RadialDisplacement(ids=np.arange(1, n + 1), rel_before=rel, displacement=u * d_r[:, None], r=r, d_r=d_r,
                            radius_before=np.full(n, 0.5), centre=np.zeros(3), centre_displacement=np.zeros(3),
                            r_in=0.55, r_in_before=0.5)
    edges = np.arange(math.ceil(R_OUT) + 1, dtype=float)
    keep = r <= R_OUT - 1.0
    return {"rd": rd, "r_out": R_OUT, "edges": edges, "keep": keep, "n_atoms": n}


def test_flip_variance_is_the_surrogates_shell_mean_variance():
    # brute force: the variance of the shell means of many random surrogates (random rotations and signs)
    run = synthetic_run(1)
    rd, edges, keep = run["rd"], run["edges"], run["keep"]
    res2, amp = clean_residual(rd, R_OUT, edges, l_remove=2, r_min=rd.r_in)
    res3, _ = clean_residual(rd, R_OUT, edges, l_remove=3, r_min=rd.r_in)
    from scipy.spatial.transform import Rotation
    rotations = Rotation.random(256, np.random.default_rng(5)).as_matrix()
    gram = flip_variance_terms(rd, [res2, res3], edges, keep, rotations)
    rng = np.random.default_rng(2)
    mix = 0.6 * res2 + 0.4 * res3
    for residual, expected in ((res2, gram[0, 0]), (mix, 0.36 * gram[0, 0] + 0.48 * gram[0, 1] + 0.16 * gram[1, 1])):
        draws = np.array([shell_means(surrogate(rd, residual, classical_truth(amp, R_OUT), edges, R_OUT, rng),
                                      edges, keep) for _ in range(3000)])
        measured = np.var(draws, axis=0, ddof=1)
        ok = np.isfinite(expected) & (expected > 0)
        assert ok.sum() >= 5
        # 3000 draws: about 3 % in a variance; the 256 fixed rotations add a little
        np.testing.assert_allclose(measured[ok], expected[ok], rtol=0.12)
        # and it is not the unflipped residual's own shell-mean square (which the flips must change)
        assert not np.allclose(expected[ok], shell_means(
            type(rd)(**{**rd.__dict__, "d_r": np.nan_to_num(residual)}), edges, keep)[ok] ** 2, rtol=0.12)


def two_seed_points(target) -> list[dict]:
    """Four synthetic runs, two points of two seeds, whose seed scatter is ``target(run)`` per shell."""
    runs = []
    for point in (0, 1):
        pair = [synthetic_run(10 * point + s) for s in (1, 2)]
        for sign, run in zip((1.0, -1.0), pair):
            run["point"] = ("p", point)
            run["model_var"] = np.ones(len(run["edges"]) - 1)
            runs.append(run)
        # two seeds at +-c have a sum of squared deviations 2 c**2 with 1 degree of freedom
        var = target(pair)
        for sign, run in zip((1.0, -1.0), pair):
            run["seed_means"] = sign * np.sqrt(var / 2.0)
    return runs


def gram_of(run, degrees=(2, 3)):
    from scipy.spatial.transform import Rotation
    from calibrate import MATCH_ROTATION_SEED, MATCH_ROTATIONS
    res = [clean_residual(run["rd"], R_OUT, run["edges"], l_remove=l, r_min=run["rd"].r_in)[0] for l in degrees]
    rot = Rotation.random(MATCH_ROTATIONS, np.random.default_rng(MATCH_ROTATION_SEED)).as_matrix()
    return flip_variance_terms(run["rd"], res, run["edges"], run["keep"], rot)


def test_matched_cleaning_brings_the_surrogates_to_the_seed_scatter():
    # seed scatter between the l <= 2 and the l <= 3 surrogates' variance: a mixture of the two matches it
    def between(pair):
        g = [gram_of(run) for run in pair]
        return np.sqrt(np.mean([x[0, 0] for x in g], axis=0) * np.mean([x[1, 1] for x in g], axis=0))

    runs = two_seed_points(between)
    choice = choose_cleaning(runs, (2, 3, 4), n_check=0, seed=0, block=None, match=True)
    scores = choice["median_surrogate_over_seed"]
    assert scores["2"] > 1.0 > scores["3"] > scores["4"]
    assert choice["pair"] == [2, 3] and 0.0 < choice["fraction_of_next_degree"] < 1.0
    assert choice["l_remove"] == pytest.approx(2 + choice["fraction_of_next_degree"], abs=1e-4)
    assert choice["matched_median_surrogate_over_seed"] == pytest.approx(1.0, abs=2e-3)
    # every run carries the mixture and its exact variance, and the choice does not depend on a seed
    assert all(np.isfinite(run["sur_var_plain"][1:]).any() and run["sur_var"] is not None for run in runs)
    again = choose_cleaning(two_seed_points(between), (2, 3, 4), n_check=5, seed=99, block=3, match=True)
    assert again["l_remove"] == choice["l_remove"]


def test_matched_cleaning_without_a_bracket_takes_the_closest_degree():
    # seeds much noisier than any cleaning's surrogates: nothing to interpolate, the least cleaning is used
    runs = two_seed_points(lambda pair: 50.0 * gram_of(pair[0])[0, 0])
    choice = choose_cleaning(runs, (2, 3, 4), n_check=0, seed=0, block=None, match=True)
    assert all(v < 1.0 for v in choice["median_surrogate_over_seed"].values())
    assert choice["l_remove"] == 2 and choice["fraction_of_next_degree"] == 0.0
    assert parse_l_remove("match") == (1, 2, 3, 4)


@pytest.mark.parametrize("name", ["replica_n2000", "replica_n4000", "replica_n5000", "replica2_n5000", "replica_n10000",
                                  "replica_n20000", "replica_n42876", "stiff_replica_n42876"])
def test_committed_matched_cleanings_are_the_same_in_both_scripts(name):
    # the random-check choice ('auto') differed between calibrate.py and calibrate_joint.py on the
    # same runs (N = 10000); the matched one is a property of the runs, so the two files must agree
    import json
    results = REPO / "validation" / "results"
    single = json.loads((results / f"calibration_match_{name}.json").read_text())
    joint = json.loads((results / f"calibration_joint_match_{name}.json").read_text())
    assert "--l-remove match" in single["command"] and "--l-remove match" in joint["command"]
    assert single["l_remove"] == joint["l_remove"]
    assert single["l_remove_choice"]["median_surrogate_over_seed"] == joint["l_remove_choice"]["median_surrogate_over_seed"]
    choice = single["l_remove_choice"]
    if 0 < choice["fraction_of_next_degree"] < 1:
        assert choice["matched_median_surrogate_over_seed"] == pytest.approx(1.0, abs=2e-3)
