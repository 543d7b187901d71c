"""The shell-mean covariance estimator against closed forms and known limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kappamap.shellnoise import (
    METHOD_FALLBACK_INDEPENDENT,
    METHOD_FALLBACK_SCALED,
    METHOD_SPECTRAL,
    METHOD_UNUSABLE,
    real_harmonics,
    seed_covariance,
    shell_covariance,
    shrink_correlation,
    variance_factor,
)


def fibonacci_sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    """n nearly evenly spread unit vectors, randomly rotated."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5**0.5) * i
    u = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return u @ q


def shells_of_points(rng: np.random.Generator, counts: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Evenly covered shells k = 1, 2, ... (radius k + 0.5 +- jitter) and their edges."""
    pts = []
    for k, n in enumerate(counts, start=1):
        u = fibonacci_sphere(n, rng)
        pts.append(u * (k + 0.5 + rng.uniform(-0.3, 0.3, (n, 1))))
    return np.vstack(pts), np.arange(len(counts) + 2, dtype=float)


def test_real_harmonics_are_orthonormal():
    u = fibonacci_sphere(40000, np.random.default_rng(0))
    y = real_harmonics(u, 6)
    gram = y.T @ y * (4 * math.pi / len(u))
    np.testing.assert_allclose(gram, np.eye(49), atol=2e-3)
    np.testing.assert_allclose(y[:, 0], 1 / math.sqrt(4 * math.pi))


def test_independent_noise_gives_the_independent_particle_variance():
    # white noise: every normalised coefficient has mean square sigma^2 / N
    rng = np.random.default_rng(1)
    pts = rng.uniform(-8, 8, (12000, 3))
    pts = pts[np.linalg.norm(pts, axis=1) < 8]
    edges = np.arange(9.0)
    ratios = []
    for _ in range(50):
        sc = shell_covariance(pts, 0.01 * rng.standard_normal(len(pts)), edges, base="spectral", correction=None)
        ratios.append(np.diag(sc.cov) / sc.var_independent)
    ratios = np.array(ratios)
    spectral = sc.method == METHOD_SPECTRAL
    assert spectral[2:].all()
    mean = np.nanmean(ratios[:, spectral], axis=0)
    # each draw has >= 40 modes (sd of one ratio <= 0.23): 50 draws give +-0.035
    np.testing.assert_allclose(mean, 1.0, atol=0.12)


def test_isotropic_random_field_recovers_its_closed_form_covariance():
    """Band-limited flat-spectrum field (l <= 6) plus white noise on evenly covered shells.

    For fixed points the shell mean m_k = sum_lm a_lm mean_k(Y_lm) + noise, so
    Var(m_k) = C sum_lm mean_k(Y_lm)^2 + sigma^2 / N_k exactly.
    """
    rng = np.random.default_rng(2)
    counts = [400, 700, 1000]
    pts, edges = shells_of_points(rng, counts)
    u = pts / np.linalg.norm(pts, axis=1)[:, None]
    y = real_harmonics(u, 6)
    shell = np.floor(np.linalg.norm(pts, axis=1)).astype(int)
    c_l, sigma = 4e-4, 0.004
    true = np.array([c_l * np.sum(y[shell == k].mean(0) ** 2) + sigma**2 / np.count_nonzero(shell == k)
                     for k in (1, 2, 3)])
    est, means = [], []
    for _ in range(60):
        d = y @ (math.sqrt(c_l) * rng.standard_normal(y.shape[1])) + sigma * rng.standard_normal(len(pts))
        sc = shell_covariance(pts, d, edges, l_min=1, l_max=6, base="spectral", correction=None)
        est.append(np.diag(sc.cov)[1:4])
        means.append([d[shell == k].mean() for k in (1, 2, 3)])
    est = np.array(est)
    assert np.all(sc.method[1:4] == METHOD_SPECTRAL)
    # the estimator's own sampling error: 48 modes per draw, 60 draws -> ~3 %
    np.testing.assert_allclose(est.mean(0) / true, 1.0, atol=0.1)
    # the brute-force reference of the same generator agrees with the closed form
    np.testing.assert_allclose(np.var(means, axis=0) / true, 1.0, atol=0.3)


def test_cross_shell_correlation_is_recovered():
    rng = np.random.default_rng(3)
    # two shells share a fraction rho of their field: corr of the coefficients = rho
    rho = 0.6
    q = 4000
    common = rng.standard_normal(q)
    a = np.column_stack([math.sqrt(rho) * common + math.sqrt(1 - rho) * rng.standard_normal(q)
                         for _ in range(2)])
    corr, lam = shrink_correlation(a)
    assert lam < 0.05
    assert abs(corr[0, 1] - rho * (1 - lam)) < 0.04


def test_shrinkage_keeps_the_matrix_invertible():
    rng = np.random.default_rng(4)
    # 3 samples of 10 variables: the sample correlation is singular
    corr, lam = shrink_correlation(rng.standard_normal((3, 10)), min_eigenvalue=0.05)
    assert np.linalg.eigvalsh(corr).min() >= 0.05 - 1e-12
    assert 0 < lam <= 1
    np.testing.assert_allclose(np.diag(corr), 1.0)


def test_few_particles_fall_back_with_a_reason():
    rng = np.random.default_rng(5)
    pts, edges = shells_of_points(rng, [12, 500, 800])
    sc = shell_covariance(pts, rng.standard_normal(len(pts)), edges, base="spectral", correction=None)
    assert sc.method[1] == METHOD_FALLBACK_SCALED
    assert sc.method[2] == METHOD_SPECTRAL
    assert sc.method[0] == METHOD_UNUSABLE and np.all(np.isnan(sc.cov[0]))
    assert "too few particles" in sc.reason
    assert np.isfinite(sc.cov[1, 1]) and sc.cov[1, 1] > 0
    # every shell too small: the independent-particle variance, said so
    pts, edges = shells_of_points(rng, [12, 14])
    sc = shell_covariance(pts, rng.standard_normal(len(pts)), edges, base="spectral", correction=None)
    assert np.all(sc.method[1:3] == METHOD_FALLBACK_INDEPENDENT)
    np.testing.assert_allclose(np.diag(sc.cov)[1:3], sc.var_independent[1:3])
    assert "independent-particle variance" in sc.reason


@pytest.mark.parametrize("values", ["zero", "nan"])
def test_degenerate_profiles_do_not_raise(values):
    rng = np.random.default_rng(6)
    pts, edges = shells_of_points(rng, [300, 500])
    d = np.zeros(len(pts)) if values == "zero" else np.full(len(pts), np.nan)
    sc = shell_covariance(pts, d, edges, r_out=3.0)
    assert np.all(np.isnan(sc.cov))
    if values == "zero":
        assert "zero variance" in sc.reason


def test_seed_covariance_recovers_a_known_covariance():
    rng = np.random.default_rng(7)
    c = np.array([[1.0, 0.5, 0.1], [0.5, 2.0, 0.3], [0.1, 0.3, 0.5]]) * 1e-6
    draws = rng.multivariate_normal(np.zeros(3), c, size=4000)
    cov, lam, reason = seed_covariance(draws)
    assert reason == ""
    np.testing.assert_allclose(cov * len(draws), c, rtol=0.1, atol=3e-8)
    one = seed_covariance(draws[:1])
    assert np.all(np.isnan(one[0])) and one[2]


def test_variance_factor_is_exp_of_the_polynomial():
    x = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(variance_factor(x, (0.1, -0.2, 0.3)), np.exp(0.1 - 0.2 * x + 0.3 * x * x))


def test_default_model_is_the_corrected_independent_variance():
    from kappamap.shellnoise import DEFAULT_CORRECTION

    rng = np.random.default_rng(8)
    pts, edges = shells_of_points(rng, [300, 600, 900])
    sc = shell_covariance(pts, rng.standard_normal(len(pts)), edges, r_out=4.0)
    g = variance_factor(sc.r_mean / 4.0, DEFAULT_CORRECTION)
    np.testing.assert_allclose(np.diag(sc.cov)[1:4], (g * sc.var_independent)[1:4], rtol=1e-12)
    assert np.linalg.eigvalsh(sc.cov[1:4, 1:4]).min() > 0
