"""Generalised least squares with a shell covariance (fit_profile(cov=...)) on synthetic data."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from kappamap.cli import json_safe
from kappamap.fit import fit_dataset, fit_profile
from kappamap.fit.covariance import regularise_covariance
from kappamap.models import d0_from_amplitude, screened_basis, screened_model

R_OUT = 25.0
R_IN = 0.65
R = np.arange(1.5, 25.0, 1.0)
COUNT = np.full(R.shape, 100)


def correlated_cov(sem, rho):
    """C_ij = s_i s_j rho^|i-j| (neighbouring shells correlated by rho) [lj length^2]."""
    idx = np.arange(len(sem))
    return np.outer(sem, sem) * rho ** np.abs(idx[:, None] - idx[None, :])


def truth(kappa2, d0=0.04):
    amp = d0 / d0_from_amplitude(1.0, kappa2, R_IN, R_OUT)
    return screened_model(R, amp, kappa2, R_OUT)


def test_diagonal_covariance_equals_sem_fit():
    rng = np.random.default_rng(1)
    sem = 2e-3 / R
    y = truth(0.09) + sem * rng.standard_normal(R.shape)
    a = fit_profile(R, y, sem, COUNT, R_OUT, R_IN)
    b = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=np.diag(sem**2))
    assert a.covariance == "diagonal" and b.covariance == "full"
    for key in ("kappa2", "kappa_lo", "kappa_hi", "chi2_classical", "chi2_screened", "delta_bic", "d0_err"):
        assert getattr(b, key) == pytest.approx(getattr(a, key), rel=1e-8, abs=1e-12), key
    assert b.cov_regularisation == ""


def test_gls_chi2_is_the_brute_force_quadratic_form():
    """chi2 from the fit equals min_A (y - A b)^T C^-1 (y - A b) computed directly."""
    rng = np.random.default_rng(2)
    sem = 2e-3 / R
    cov = correlated_cov(sem, 0.4)
    y = truth(0.25) + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape)
    res = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=cov, inflate_errors=False)
    ci = np.linalg.inv(cov)
    for k2, chi2 in ((0.0, res.chi2_classical), (res.kappa2, res.chi2_screened)):
        b = screened_basis(R, k2, R_OUT)
        a = (b @ ci @ y) / (b @ ci @ b)
        r = y - a * b
        assert chi2 == pytest.approx(float(r @ ci @ r), rel=1e-9)
    # and it differs from the diagonal chi2: the correlation is used
    diag = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, inflate_errors=False)
    assert abs(diag.chi2_screened - res.chi2_screened) > 0.05 * res.chi2_screened


def _interval_coverage(kappa2, rho, n, seed, use_cov=True, sem_scale=2e-3):
    rng = np.random.default_rng(seed)
    sem = sem_scale / R
    cov = correlated_cov(sem, rho)
    chol = np.linalg.cholesky(cov)
    kt = math.sqrt(abs(kappa2))
    y0 = truth(kappa2)
    hits, asym = 0, []
    for _ in range(n):
        y = y0 + chol @ rng.standard_normal(R.shape)
        res = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=cov if use_cov else None,
                          inflate_errors=False)
        hits += res.kappa_lo <= kt <= res.kappa_hi
        asym.append((res.kappa_hi - res.kappa, res.kappa - res.kappa_lo, res.kappa_lo))
    return hits / n, np.array(asym)


@pytest.mark.parametrize("kappa", [0.3, 0.5, 0.8])
def test_interval_coverage_with_correlated_noise(kappa):
    """[kappa_lo, kappa_hi] covers the true kappa in ~68 % of draws of correlated noise.

    200 draws: binomial sd 0.033, so 0.58-0.78 is a 3-sigma band; a 1.5x
    too narrow interval would give ~0.50, a 1.5x too wide one ~0.87.
    """
    cov, _ = _interval_coverage(kappa**2, 0.4, n=200, seed=int(kappa * 100))
    assert 0.58 <= cov <= 0.78, cov


def test_ignoring_the_correlation_breaks_coverage():
    """The same data fitted as independent shells: intervals too narrow (positive correlation)."""
    gls, _ = _interval_coverage(0.25, 0.6, n=200, seed=5)
    diag, _ = _interval_coverage(0.25, 0.6, n=200, seed=5, use_cov=False)
    assert 0.58 <= gls <= 0.78, gls
    assert diag < gls - 0.1, (diag, gls)


def test_interval_near_zero_is_asymmetric_and_covers():
    """Classical truth (kappa = 0): kappa_lo = 0 whenever the kappa2 interval holds 0, coverage ~0.68."""
    cov, asym = _interval_coverage(0.0, 0.4, n=200, seed=11)
    assert 0.58 <= cov <= 0.78, cov
    assert np.mean(asym[:, 2] == 0.0) >= 0.58  # kappa_lo = 0 whenever 0 is covered
    # kappa = 0.05, barely resolved: intervals often end at kappa_lo = 0 and are
    # then asymmetric about kappa (the kink of sqrt|kappa2|)
    cov_small, asym_small = _interval_coverage(0.05**2, 0.4, n=200, seed=12)
    assert 0.58 <= cov_small <= 0.80, cov_small
    upper, lower, k_lo = asym_small.T
    assert np.mean(k_lo == 0.0) > 0.3
    assert np.mean(np.abs(upper - lower) > 0.2 * (upper + lower)) > 0.5


def test_singular_covariance_is_regularised_and_recorded():
    """A rank-3 covariance (as from 4 seeds) is floored, recorded, and the fit still works."""
    rng = np.random.default_rng(3)
    sem = 2e-3 / R
    dev = rng.standard_normal((4, len(R))) * sem
    dev -= dev.mean(axis=0)
    cov = dev.T @ dev / 3
    y = truth(0.09) + sem * rng.standard_normal(R.shape)
    res = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=cov)
    assert res.covariance == "full"
    assert "floored" in res.cov_regularisation
    assert math.isfinite(res.kappa) and res.response in ("anomalous", "undetermined", "quasi-elastic")
    reg, note = regularise_covariance(cov, 1e-3)
    w = np.linalg.eigvalsh(reg / np.sqrt(np.outer(np.diag(reg), np.diag(reg))))
    assert w.min() > 0.9e-3 * w.max()
    np.testing.assert_allclose(np.diag(reg), np.diag(cov), rtol=1e-12)  # sems unchanged


def test_nan_rows_and_bad_covariances_never_raise():
    rng = np.random.default_rng(4)
    sem = 2e-3 / R
    cov = correlated_cov(sem, 0.3)
    y = truth(0.09) + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape)
    c = cov.copy()
    c[0, :] = c[:, 0] = np.nan  # an unusable shell, as profile.nc marks it
    res = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=c)
    assert res.n_shells == len(R) - 1 and res.covariance == "full"
    c2 = cov.copy()
    c2[3, 5] = c2[5, 3] = np.nan
    res2 = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=c2)
    assert "non-finite" in res2.cov_regularisation
    for bad in (np.full_like(cov, np.nan), np.zeros_like(cov), -cov):
        out = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=bad)
        assert out.response == "undetermined" and out.reason
        json.dumps(json_safe(out.to_dict()), allow_nan=False)
    indefinite = cov.copy()
    indefinite[np.arange(len(R) - 1), np.arange(1, len(R))] *= 3.0
    indefinite[np.arange(1, len(R)), np.arange(len(R) - 1)] *= 3.0
    ok = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=indefinite)
    assert "floored" in ok.cov_regularisation and math.isfinite(ok.chi2_screened)
    with pytest.raises(ValueError, match="cov must have shape"):
        fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=cov[:3, :3])


def test_fit_dataset_uses_d_r_cov_and_flags_its_absence():
    rng = np.random.default_rng(6)
    sem = 2e-3 / R
    cov = correlated_cov(sem, 0.4)
    y = truth(0.09) + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape)
    base = {"d_r": ("r", y), "d_r_sem": ("r", sem), "count": ("r", COUNT)}
    attrs = {"r_out": R_OUT, "r_in": R_IN}
    with_cov = xr.Dataset({**base, "d_r_cov": (("r", "r_"), cov)}, coords={"r": R, "r_": R}, attrs=attrs)
    without = xr.Dataset(base, coords={"r": R}, attrs=attrs)
    a, b = fit_dataset(with_cov), fit_dataset(without)
    ref = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, cov=cov)
    assert a.covariance == "full" and a.kappa2 == pytest.approx(ref.kappa2, rel=1e-10)
    assert a.notes == ""
    assert b.covariance == "diagonal" and "no d_r_cov" in b.notes
    assert fit_dataset(with_cov, use_cov=False).covariance == "diagonal"
