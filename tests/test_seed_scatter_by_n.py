"""The per-N validation of the error model (validation/seed_scatter.py --by-n) on synthetic
seeds with a known variance law: the pooled ratio, the maximum-likelihood fit of log g, the
leave-one-N-out choice and the per-seed pulls must give back what was put in."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "validation"))
import seed_scatter as ss  # noqa: E402

from kappamap.shellnoise import DEFAULT_CORRECTION, variance_factor  # noqa: E402

WALL = 1.4


def _point(rng, n_atoms, k_n, inflation, n_seeds, log_g, seed_scale=None, offset_seed=None,
           amplitude_scatter=0.0):
    """Seeds of one point: shell means = classical profile + noise of variance g(x, N) v_ind."""
    r_out = 9.0 * (n_atoms / 2000.0) ** (1.0 / 3.0)
    n_sh = int(math.ceil(r_out))
    edges = np.arange(n_sh + 1, dtype=float)
    r_mean = edges[:-1] + 0.5
    r_mean[-1] = min(r_mean[-1], r_out - WALL - 0.3)
    count = np.where(r_mean < r_out - WALL, 4.0 * np.pi * r_mean**2 * 0.7, 0.0)
    count[0] = 0.0  # the inflated sphere's shell is not fitted
    x = r_mean / r_out
    runs = []
    for s in range(n_seeds):
        scale = 1.0 if seed_scale is None else seed_scale[s]
        var_ind = scale * 1e-6 * (1.0 + x) / np.maximum(count, 1.0)
        sd = np.sqrt(np.exp(log_g(x, n_atoms)) * var_ind)
        amp = 1e-3 * (1.0 + amplitude_scatter * rng.standard_normal())
        d = amp * (r_out**3 / r_mean**2 - r_mean) / r_out**2 + sd * rng.standard_normal(n_sh)
        if offset_seed == s:
            d = d + 10.0 * sd
        d = np.where(count > 0, d, np.nan)
        runs.append(dict(n_atoms=n_atoms, k_n=k_n, phi=0.65, seed=s + 1, inflation=inflation,
                         r_out=r_out, r_in=0.55, pressure_over_k_n=1e-3, d_r=d, r_mean=r_mean.copy(),
                         count=count, var_ind=np.where(count > 0, var_ind, np.nan),
                         var_spec=np.where(count > 0, var_ind, np.nan)))
    return (n_atoms, k_n, 0.65, inflation), runs


def _groups(rng, log_g, sizes=(2000, 5000, 10000, 20000), points=12, seeds=8):
    groups = {}
    for n in sizes:
        for p in range(points):
            key, runs = _point(rng, n, 1000.0 + p, 10.0, seeds, log_g)
            groups[key] = runs
    return groups


def current(x, n):
    return np.log(variance_factor(x, DEFAULT_CORRECTION))


def test_pooled_ratio_is_one_for_the_true_model_and_two_when_the_noise_is_doubled():
    rng = np.random.default_rng(1)
    right = ss.shell_rows(_groups(rng, current), WALL)
    assert ss.pooled_ratio(right, np.ones(len(right["S"]), bool))["ratio"] == pytest.approx(1.0, abs=0.06)
    doubled = ss.shell_rows(_groups(rng, lambda x, n: current(x, n) + math.log(2.0)), WALL)
    r = ss.pooled_ratio(doubled, np.ones(len(doubled["S"]), bool))
    assert r["ratio"] == pytest.approx(2.0, rel=0.06)
    assert r["sampling_error"] == pytest.approx(math.sqrt(2.0 / r["dof"]))
    # positions: the partial shell next to the cut is rank 0 from the cut, and lies within 1 lj length
    cut = doubled["rank_from_cut"] == 0
    assert np.all(doubled["d_cut"][cut] < 1.0) and np.all(doubled["d_cut"] >= 0)


def test_maximum_likelihood_recovers_a_size_dependent_law():
    rng = np.random.default_rng(2)
    truth = (-0.4, 0.5, 0.3)  # log g = c0 + c1 x + c2 log(N / 4000)
    rows = ss.shell_rows(_groups(rng, lambda x, n: truth[0] + truth[1] * x + truth[2] * math.log(n / 4000)),
                         WALL)
    c = ss.fit_log_g(rows, np.ones(len(rows["S"]), bool), ("x", "log_n"))
    assert c == pytest.approx(truth, abs=0.12)


def test_size_analysis_prefers_the_true_model_out_of_fold_and_keeps_the_current_one_when_true():
    rng = np.random.default_rng(3)
    res = ss.size_analysis(_groups(rng, lambda x, n: current(x, n) + 0.4 * math.log(n / 4000)), WALL)
    d = res["leave_one_n_out"]["total_nll_minus_current"]
    assert d["x_log_n"] < -20.0  # the true law wins clearly out of fold
    assert res["per_n"]["20000"]["all"]["ratio"] == pytest.approx(math.exp(0.4 * math.log(5)), rel=0.15)
    res = ss.size_analysis(_groups(rng, current), WALL)
    d = res["leave_one_n_out"]["total_nll_minus_current"]
    assert min(d.values()) > -5.0  # nothing beats the true (current) model by more than noise


def test_seed_pulls_are_one_for_unequal_seeds_and_flag_an_outlier():
    rng = np.random.default_rng(4)
    scale = np.array([1.0, 1.0, 30.0, 1.0, 100.0, 1.0, 3.0, 1.0])
    groups = dict(_point(rng, 20000, 1000.0 + p, 10.0, 8, current, seed_scale=scale) for p in range(40))
    pulls = np.array([v["pull"] for v in ss.seed_pulls(groups).values()])
    # unequal stated variances, each right for its run: every seed's mean pull is 1
    assert pulls.mean(0) == pytest.approx(np.ones(8), abs=0.15)
    key, runs = _point(rng, 20000, 1.0, 10.0, 8, current, offset_seed=5)
    p = ss.seed_pulls({key: runs})[key]["pull"]
    assert p[5] > 50.0 and np.median(p) < 10.0


def test_per_seed_rows_give_a_mean_pull_of_one_and_find_a_size_law():
    rng = np.random.default_rng(5)
    scale = np.array([1.0, 1.0, 30.0, 1.0, 100.0, 1.0, 3.0, 1.0])
    groups = dict(_point(rng, 20000, 1000.0 + p, 10.0, 8, current, seed_scale=scale) for p in range(40))
    rows = ss.pull_rows(groups, WALL)
    assert ss.pooled_ratio(rows, np.ones(len(rows["S"]), bool))["ratio"] == pytest.approx(1.0, abs=0.1)
    # a pooled ratio over seeds of very unequal variance is dominated by the noisiest seed, but its
    # expectation is still 1 when every run's variance is right
    pooled = ss.shell_rows(groups, WALL)
    assert ss.pooled_ratio(pooled, np.ones(len(pooled["S"]), bool))["ratio"] == pytest.approx(1.0, abs=0.2)
    rows = ss.pull_rows(_groups(rng, lambda x, n: current(x, n) + 0.4 * math.log(n / 4000)), WALL)
    lo = ss.leave_one_n_out(rows, [2000, 5000, 10000, 20000])
    assert lo["total_nll_minus_current"]["x_log_n"] < -20.0
    assert lo["models"]["x_log_n"]["coefficients"][2] == pytest.approx(0.4, abs=0.1)


def test_projected_pulls_ignore_amplitude_scatter_and_keep_a_wrong_variance():
    """A packing-to-packing scatter of the classical amplitude (which a fit with a free
    amplitude absorbs) makes the raw pulls large; the projected pulls stay at 1, and still
    see a variance that is wrong by a factor of 2 in every shell."""
    rng = np.random.default_rng(6)
    groups = dict(_point(rng, 20000, 1000.0 + p, 10.0, 8, current, amplitude_scatter=0.3)
                  for p in range(30))
    raw = np.concatenate([v["pull"] for v in ss.seed_pulls(groups).values()])
    proj = np.concatenate([v["pull"] for v in ss.seed_pulls(groups, project_classical=True).values()])
    assert raw.mean() > 5.0
    assert proj.mean() == pytest.approx(1.0, abs=0.1)
    doubled = dict(_point(rng, 20000, 1000.0 + p, 10.0, 8, lambda x, n: current(x, n) + math.log(2.0),
                          amplitude_scatter=0.3) for p in range(30))
    proj2 = np.concatenate([v["pull"] for v in ss.seed_pulls(doubled, project_classical=True).values()])
    assert proj2.mean() == pytest.approx(2.0, rel=0.1)
    summary = ss.pull_summary(groups, project_classical=True)["20000"]
    assert summary["mean"] == pytest.approx(proj.mean())
    assert summary["mean_jackknife_error"] < 0.1
    assert set(summary["by_case"]) == {ss.case_label(1000.0 + p, 0.65) for p in range(30)}
