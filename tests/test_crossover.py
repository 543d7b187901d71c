"""The crossover pressure: logistic maximum likelihood and its bootstrap interval over seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize

from kappamap.crossover import crossover_pressure, logistic_fit


def _draw(rng, p_star=1e-3, slope=-3.0, n_seeds=12, decades=(-4.0, -2.0), n_points=8):
    """Synthetic curve: anomalous with probability 1/(1+exp(-slope (log10 p - log10 p*))) per run."""
    x = np.repeat(np.linspace(*decades, n_points), n_seeds)
    prob = 1.0 / (1.0 + np.exp(-slope * (x - math.log10(p_star))))
    return 10.0**x, rng.random(len(x)) < prob


def test_logistic_fit_solves_the_score_equations_and_matches_a_brute_force_optimum():
    rng = np.random.default_rng(1)
    x = rng.uniform(-4, -2, 400)
    y = (rng.random(400) < 1 / (1 + np.exp(-(2.0 + 1.5 * x)))).astype(float)
    ridge = 1e-3

    def nll(beta):
        eta = beta[0] + beta[1] * x
        return np.sum(np.logaddexp(0, eta) - y * eta) + 0.5 * ridge * beta[1] ** 2

    a, b = logistic_fit(x, y, ridge=ridge)
    prob = 1 / (1 + np.exp(-(a + b * x)))
    # the penalised score vanishes at the maximum
    assert abs(np.sum(y - prob)) < 1e-8
    assert abs(np.sum((y - prob) * x) - ridge * b) < 1e-8
    brute = optimize.minimize(nll, [0.0, 0.0], method="BFGS", options={"gtol": 1e-10}).x
    assert a == pytest.approx(brute[0], abs=1e-5)
    assert b == pytest.approx(brute[1], abs=1e-5)


def test_perfectly_separated_classes_give_a_finite_crossover_between_the_two_points():
    p = np.repeat([1e-4, 1e-3, 1e-2], 4)
    anomalous = p < 5e-4
    result = crossover_pressure(p, anomalous, n_boot=200)
    assert 1e-4 < result.p_star < 1e-3
    assert result.slope < 0


def test_the_crossover_of_a_known_curve_lies_in_its_interval():
    result = crossover_pressure(*_draw(np.random.default_rng(3), n_seeds=40), n_boot=400)
    assert result.p_star_lo < 1e-3 < result.p_star_hi
    assert result.p_star_lo < result.p_star < result.p_star_hi
    assert result.reason == ""


def test_bootstrap_interval_covers_the_true_crossover_at_its_level():
    rng = np.random.default_rng(7)
    trials = 120
    covered = 0
    for t in range(trials):
        res = crossover_pressure(*_draw(rng), level=0.68, n_boot=200, seed=t)
        covered += bool(res.p_star_lo <= 1e-3 <= res.p_star_hi)
    rate = covered / trials
    # binomial sd at 0.68 over 120 trials is 0.043; a percentile bootstrap may undercover a little
    assert 0.55 <= rate <= 0.82, rate


@pytest.mark.parametrize("all_anomalous", [True, False])
def test_one_class_only_has_no_crossover_and_says_why(all_anomalous):
    p = np.repeat([1e-4, 1e-3, 1e-2], 3)
    result = crossover_pressure(p, np.full(len(p), all_anomalous))
    assert math.isnan(result.p_star)
    assert "no crossover" in result.reason


def test_a_crossover_beyond_the_sampled_pressures_is_not_reported():
    rng = np.random.default_rng(5)
    # p* = 1e-1 while the data stop at 1e-2: the fraction never reaches one half inside them
    result = crossover_pressure(*_draw(rng, p_star=1e-1, slope=-1.0, n_seeds=10), n_boot=100)
    assert math.isnan(result.p_star)
    assert "outside the sampled range" in result.reason
    assert math.isnan(result.p_star_hi)


def test_a_single_pressure_point_is_degenerate_not_an_error():
    result = crossover_pressure([1e-3, 1e-3, 1e-3], [True, False, True])
    assert math.isnan(result.p_star)
    assert "need at least 2" in result.reason


def test_invalid_pressures_are_left_out():
    p = np.array([1e-4, 1e-4, np.nan, -1.0, 1e-2, 1e-2])
    result = crossover_pressure(p, [True, True, True, True, False, False], n_boot=50)
    assert result.n_runs == 4
    assert result.n_points == 2


def test_the_batched_bootstrap_fit_equals_the_single_fit_row_by_row():
    from kappamap.crossover import _logistic_fit_batch

    rng = np.random.default_rng(11)
    x = rng.uniform(-4, -2, (20, 60))
    y = rng.random((20, 60)) < 1 / (1 + np.exp(2.5 * (x + 3)))
    a, b = _logistic_fit_batch(x, y.astype(float), ridge=1e-3)
    for row in range(20):
        a1, b1 = logistic_fit(x[row], y[row], ridge=1e-3)
        assert a[row] == pytest.approx(a1, abs=1e-7)
        assert b[row] == pytest.approx(b1, abs=1e-7)


def test_the_table_of_interleaved_curves_equals_each_curve_fitted_alone():
    from kappamap.crossover import crossover_table

    rng = np.random.default_rng(5)
    curves = [((2000, k_n, 10.0), p_star) for k_n, p_star in ((1e3, 1e-3), (1e4, 3e-3), (1e5, 1e-4))]
    pressure, anomalous, curve, point = [], [], [], []
    for key, p_star in curves:
        p, y = _draw(rng, p_star=p_star, n_seeds=5, n_points=6)
        pressure += list(p)
        anomalous += list(y)
        curve += [key] * len(p)
        point += [(key, float(v)) for v in p]
    order = rng.permutation(len(pressure))  # the runs of the curves interleaved, as read from disk
    shuffled = [[seq[i] for i in order] for seq in (pressure, anomalous, curve, point)]
    table = crossover_table(*shuffled, n_boot=200)
    assert [key for key, _ in table] == sorted(key for key, _ in curves)
    for key, result in table:
        rows = [i for i, c in enumerate(shuffled[2]) if c == key]
        alone = crossover_pressure(np.array(shuffled[0])[rows], np.array(shuffled[1])[rows],
                                   np.array([hash(shuffled[3][i]) for i in rows]), n_boot=200)
        assert result == alone
