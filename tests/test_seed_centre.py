"""The seed-scatter nulls' centre (validation/coverage.py): the mean of all seeds, or the median of the others."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from coverage import median_centre_scale, seed_deviations  # noqa: E402


def _runs(e: np.ndarray) -> list[dict]:
    """Seeds of one point whose shell means minus classical fit are the rows of ``e``."""
    return [{"point": "p", "real": {"d_r": pd.Series(row)}, "amp_gls": 0.0, "bc": np.zeros(len(row))} for row in e]


def test_median_centre_scale_against_the_exact_two_and_three_seed_cases():
    """With one other seed the median is that seed: sd sqrt(2). With two it is their mean: sd sqrt(3/2)."""
    assert abs(median_centre_scale(1) - np.sqrt(2.0)) < 0.01
    assert abs(median_centre_scale(2) - np.sqrt(1.5)) < 0.01


def test_both_centres_give_unit_variance_for_normal_seeds():
    rng = np.random.default_rng(4)
    for n in (4, 5, 8):
        e = rng.standard_normal((n, 20000))
        for centre in ("mean", "median"):
            dev = np.array([s["dev"] for s in seed_deviations(_runs(e), centre)["p"]])
            assert abs(dev.var() - 1.0) < 0.03, (n, centre, dev.var())


def test_the_median_centre_does_not_spread_one_far_packing_into_the_others():
    """One seed 10 sigma off in every shell: the mean centre gives every other seed a share of it
    (-10 / sqrt(n (n - 1)), -2.2 sigma with 5 seeds); the median of the others moves by a bounded
    amount (the far seed only shifts which order statistic is the median: about -0.37 sigma)."""
    rng = np.random.default_rng(5)
    n = 5
    e = rng.standard_normal((n, 4000))
    e[0] += 10.0
    mean_dev = np.array([s["dev"] for s in seed_deviations(_runs(e), "mean")["p"]])
    median_dev = np.array([s["dev"] for s in seed_deviations(_runs(e), "median")["p"]])
    assert abs(mean_dev[1:].mean() + 10.0 / np.sqrt(n * (n - 1))) < 0.05
    share = 10.0 / np.sqrt(n * (n - 1))
    assert abs(median_dev[1:].mean()) < 0.2 * share
    assert median_dev[0].mean() > 8.0
