"""Fits of the classical and screened models (kappamap.fit) on synthetic profiles."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from kappamap.cli import json_safe
from kappamap.fit import (
    DELTA_BIC_ANOMALOUS,
    DELTA_BIC_QUASI_ELASTIC,
    FitResult,
    fit_dataset,
    fit_profile,
)
from kappamap.models import d0_from_amplitude, screened_model

R_OUT = 25.0
R_IN = 0.65
R = np.arange(1.5, 25.0, 1.0)  # shell centres of unit shells, first one excluded
COUNT = np.full(R.shape, 100)


def synthetic(kappa2, sem_scale, rng, d0=0.04, noise_factor=1.0):
    """Screened profile with d_r(r_in) = d0, stated sem ~ 1/r, noise = noise_factor * sem."""
    amp = d0 / d0_from_amplitude(1.0, kappa2, R_IN, R_OUT)
    true = screened_model(R, amp, kappa2, R_OUT)
    sem = sem_scale * 10.0 / R
    return true + noise_factor * sem * rng.standard_normal(R.shape), sem


def fit(y, sem, **kw):
    return fit_profile(R, y, sem, COUNT, R_OUT, R_IN, **kw)


REQUIRED_KEYS = {
    "kappa2", "kappa", "kappa_err", "kappa2_err", "amplitude", "d0", "d0_classical",
    "chi2_classical", "chi2_screened", "bic_classical", "bic_screened", "delta_bic", "response",
    "reason", "n_shells", "r_min_fit", "r_max_fit", "chi2_red_classical", "chi2_red_screened",
    "dof_classical", "dof_screened", "kappa_lo", "kappa_hi", "error_scale",
}


@pytest.mark.parametrize("kappa2,sem_scale", [
    (0.09, 2e-4),      # kappa = 0.3, kappa r_out = 7.5 (two nodes)
    (0.787, 5e-4),     # kappa = 0.887 (paper), kappa r_out = 22: many local minima
    (0.25, 1e-4),      # kappa = 0.5
    (-0.04, 2e-5),     # imaginary kappa = 0.2: modified branch
    (-0.25, 2e-5),     # imaginary kappa = 0.5
])
def test_recovers_known_kappa(kappa2, sem_scale):
    rng = np.random.default_rng(12345)
    y, sem = synthetic(kappa2, sem_scale, rng)
    res = fit(y, sem)
    assert res.response == ("anomalous" if kappa2 > 0 else "fast-decay"), res.reason
    assert np.sign(res.kappa2) == np.sign(kappa2)
    assert abs(res.kappa2 - kappa2) <= 2.5 * res.kappa2_err
    assert abs(res.kappa - math.sqrt(abs(kappa2))) <= 2.5 * res.kappa_err
    assert res.kappa_lo <= res.kappa <= res.kappa_hi
    assert abs(res.d0 - 0.04) <= 3 * res.d0_err
    assert res.delta_bic > DELTA_BIC_ANOMALOUS
    assert res.chi2_screened <= res.chi2_classical
    assert res.n_shells == len(R)
    assert res.kappa_err < 0.2 * abs(res.kappa)


def test_global_search_not_trapped_in_local_minimum():
    """kappa r_out ~ 30: the profile chi2 has many minima; the true one must be found."""
    rng = np.random.default_rng(7)
    kappa2 = 1.2**2
    y, sem = synthetic(kappa2, 2e-4, rng)
    res = fit(y, sem)
    assert res.kappa == pytest.approx(1.2, abs=3 * res.kappa_err)
    # a coarse search would have missed it
    coarse = fit(y, sem, grid_step=3.0)
    assert coarse.chi2_screened >= res.chi2_screened - 1e-9


def _coverage(kappa2, sem_scale, n, seed, noise_factor=1.0):
    rng = np.random.default_rng(seed)
    kt = math.sqrt(abs(kappa2))
    hit = {True: 0, False: 0}
    scales = []
    for _ in range(n):
        y, sem = synthetic(kappa2, sem_scale, rng, noise_factor=noise_factor)
        for inflate in (True, False):
            res = fit(y, sem, inflate_errors=inflate)
            hit[inflate] += abs(res.kappa - kt) <= res.kappa_err
            if inflate:
                scales.append(res.error_scale)
    return hit[True] / n, hit[False] / n, float(np.median(scales))


def test_kappa_err_coverage():
    """|kappa_fit - kappa_true| <= kappa_err in ~68 % of draws.

    A 1.5x too large error bar would give ~0.87, a 1.5x too small one ~0.50.
    Without inflation the Delta chi2 = 1 interval is exact for this
    near-linear problem (0.685 in 2000 draws); inflation (only when
    chi2/dof > 1) widens it slightly.
    """
    cov_infl, cov_raw, _ = _coverage(0.09, 2e-4, n=300, seed=2024)
    assert 0.60 <= cov_raw <= 0.76, cov_raw
    assert 0.60 <= cov_infl <= 0.78, cov_infl
    assert cov_infl >= cov_raw


def test_inflation_restores_coverage_when_errors_understated():
    """Stated sem 2x too small: raw Delta chi2 = 1 intervals cover ~38 %, inflated ~68 %."""
    cov_infl, cov_raw, scale = _coverage(0.787, 5e-4, n=150, seed=99, noise_factor=2.0)
    assert cov_raw < 0.52, cov_raw
    assert 0.58 <= cov_infl <= 0.80, cov_infl
    assert 1.6 < scale < 2.4, scale


def test_classical_profiles_are_quasi_elastic():
    rng = np.random.default_rng(3)
    responses = []
    for _ in range(100):
        y, sem = synthetic(0.0, 2e-4, rng)
        res = fit(y, sem)
        responses.append(res.response)
        assert res.chi2_screened <= res.chi2_classical + 1e-9
        assert res.kappa_lo == 0.0 or res.kappa_lo <= res.kappa
    frac = responses.count("quasi-elastic") / len(responses)
    assert frac >= 0.9, frac
    assert responses.count("anomalous") <= 3


def test_classical_fit_values():
    rng = np.random.default_rng(4)
    y, sem = synthetic(0.0, 2e-4, rng)
    res = fit(y, sem)
    assert res.response == "quasi-elastic"
    assert res.reason == ""
    assert abs(res.d0_classical - 0.04) <= 3 * res.d0_classical_err
    assert res.delta_bic < DELTA_BIC_QUASI_ELASTIC
    # kappa near 0: the interval in kappa2 straddles 0, so kappa_lo = 0 and kappa_err >= kappa
    assert res.kappa2_lo < 0 < res.kappa2_hi
    assert res.kappa_lo == 0.0 and res.kappa_err >= res.kappa


def test_strong_screening_is_anomalous():
    rng = np.random.default_rng(5)
    for k2, sem_scale in ((0.787, 2e-4), (0.45, 2e-4), (-0.3, 2e-5)):
        for _ in range(10):
            y, sem = synthetic(k2, sem_scale, rng)
            assert fit(y, sem).response == ("anomalous" if k2 > 0 else "fast-decay")


def test_understated_errors_do_not_fake_anomalous():
    """Classical truth, errors understated 3x: inflation keeps false positives rare.

    (Measured ~3 %; without inflation nearly every draw would be "anomalous".)
    """
    rng = np.random.default_rng(6)
    n_anom = 0
    for _ in range(100):
        y, sem = synthetic(0.0, 2e-4, rng, noise_factor=3.0)
        res = fit(y, sem)
        n_anom += res.response == "anomalous"
        assert res.response != "quasi-elastic" or res.p_classical >= 1e-3
    assert n_anom <= 8


@pytest.mark.parametrize("case", ["zeros", "nan_sem", "zero_sem", "nan_d", "few_shells",
                                  "low_count", "empty", "bad_r_out", "noise_only", "inf_d"])
def test_degenerate_profiles_are_undetermined(case):
    rng = np.random.default_rng(8)
    y, sem = synthetic(0.09, 2e-4, rng)
    r, cnt, r_out = R.copy(), COUNT.copy(), R_OUT
    if case == "zeros":
        y = np.zeros_like(y)
    elif case == "nan_sem":
        sem = np.full_like(sem, np.nan)
    elif case == "zero_sem":
        sem = np.zeros_like(sem)
    elif case == "nan_d":
        y = np.full_like(y, np.nan)
    elif case == "few_shells":
        r, y, sem, cnt = r[:2], y[:2], sem[:2], cnt[:2]
    elif case == "low_count":
        cnt = np.full_like(cnt, 5)
    elif case == "empty":
        r, y, sem, cnt = (np.array([]),) * 4
    elif case == "bad_r_out":
        r_out = float("nan")
    elif case == "noise_only":
        y = sem * rng.standard_normal(y.shape)
    elif case == "inf_d":
        y = np.full_like(y, np.inf)
    res = fit_profile(r, y, sem, cnt, r_out, R_IN)
    assert res.response == "undetermined"
    assert res.reason
    json.dumps(json_safe(res.to_dict()), allow_nan=False)


def test_bad_shells_are_dropped():
    rng = np.random.default_rng(9)
    y, sem = synthetic(0.09, 2e-4, rng)
    ref = fit(y, sem)
    y2, sem2, cnt2 = y.copy(), sem.copy(), COUNT.copy()
    y2[3], sem2[5], cnt2[7] = np.nan, np.nan, 3
    sem2[9] = 0.0
    res = fit_profile(R, y2, sem2, cnt2, R_OUT, R_IN)
    assert res.n_shells == len(R) - 4
    assert res.response == "anomalous"
    assert abs(res.kappa - ref.kappa) < 3 * ref.kappa_err
    lim = fit_profile(R, y, sem, COUNT, R_OUT, R_IN, r_min=5.0, r_max=20.0)
    assert lim.r_min_fit >= 5.0 and lim.r_max_fit <= 20.0
    assert lim.n_shells == np.count_nonzero((R >= 5.0) & (R <= 20.0))


def test_to_dict_and_fit_dataset():
    rng = np.random.default_rng(10)
    y, sem = synthetic(0.09, 2e-4, rng)
    ds = xr.Dataset(
        {"d_r": ("r", y), "d_r_sem": ("r", sem), "count": ("r", COUNT)},
        coords={"r": R}, attrs={"r_out": R_OUT, "r_in": R_IN},
    )
    a = fit_dataset(ds).to_dict()
    b = fit(y, sem).to_dict()
    assert REQUIRED_KEYS <= set(a)
    assert a["response"] in ("quasi-elastic", "anomalous", "undetermined")
    assert a["kappa"] == pytest.approx(b["kappa"], rel=1e-9)
    assert a["delta_bic"] == pytest.approx(a["bic_classical"] - a["bic_screened"])
    assert isinstance(FitResult().to_dict()["kappa"], float)
    json.dumps(json_safe(a), allow_nan=False)


def test_shell_spread_removes_curvature_bias():
    """Shell means of a steep profile are biased at the shell centre; r_spread corrects it."""
    rng = np.random.default_rng(11)
    k2 = 0.09
    amp = 0.04 / d0_from_amplitude(1.0, k2, R_IN, R_OUT)
    lo, hi = R - 0.5, R + 0.5
    # exact shell means for uniform density (weight r^2), by fine quadrature
    u = np.linspace(0, 1, 2001)
    rr = lo[:, None] + u[None, :] * (hi - lo)[:, None]
    wts = rr**2
    exact = np.trapezoid(screened_model(rr, amp, k2, R_OUT) * wts, rr, axis=1) / np.trapezoid(
        wts, rr, axis=1)
    r_mean = np.trapezoid(rr * wts, rr, axis=1) / np.trapezoid(wts, rr, axis=1)
    r_std = np.sqrt(np.trapezoid((rr - r_mean[:, None]) ** 2 * wts, rr, axis=1)
                    / np.trapezoid(wts, rr, axis=1))
    sem = 2e-6 * 10.0 / R
    y = exact + sem * rng.standard_normal(R.shape)
    centre = fit_profile(R, y, sem, COUNT, R_OUT, R_IN)
    mean_only = fit_profile(r_mean, y, sem, COUNT, R_OUT, R_IN)
    spread = fit_profile(r_mean, y, sem, COUNT, R_OUT, R_IN, r_spread=r_std)
    assert spread.chi2_red_screened < 2.0
    # the mean radius alone is worse than the shell centre for a convex profile
    # (Jensen); only the two-moment evaluation removes the bias
    assert mean_only.chi2_red_screened > 3 * spread.chi2_red_screened
    assert centre.chi2_red_screened > 3 * spread.chi2_red_screened
    assert abs(spread.kappa - 0.3) < abs(mean_only.kappa - 0.3)
    assert abs(spread.kappa - 0.3) < 3e-4  # residual 4th-moment bias at this tiny sem


def test_acceptance_p_value_uses_the_inflated_errors():
    """p_classical is computed with the same error scale as the evidence; the stated one is kept."""
    from scipy.special import chdtrc

    rng = np.random.default_rng(31)
    y, sem = synthetic(0.0, 2e-4, rng, noise_factor=2.0)
    res = fit(y, sem)
    assert res.error_scale > 1.3
    assert res.p_classical == pytest.approx(chdtrc(res.dof_classical, res.chi2_classical / res.error_scale**2))
    assert res.p_classical_stated == pytest.approx(chdtrc(res.dof_classical, res.chi2_classical))
    assert res.p_classical > res.p_classical_stated
    raw = fit(y, sem, inflate_errors=False)
    assert raw.error_scale == 1.0 and raw.p_classical == pytest.approx(raw.p_classical_stated)


def test_decision_thresholds_are_fit_options():
    from kappamap.fit import DecisionRule

    rng = np.random.default_rng(32)
    y, sem = synthetic(0.09, 2e-4, rng)
    base = fit(y, sem)
    assert base.response == "anomalous"
    assert base.decision_rule["delta_bic_anomalous"] == DELTA_BIC_ANOMALOUS
    strict = fit(y, sem, delta_bic_anomalous=base.delta_bic + 1.0)
    assert strict.response == "undetermined" and "not strong" in strict.reason
    assert strict.decision_rule["delta_bic_anomalous"] == base.delta_bic + 1.0
    ruled = fit(y, sem, rule=DecisionRule(min_signal_snr=1e9))
    assert ruled.response == "undetermined" and "signal" in ruled.reason
    with pytest.raises(TypeError, match="unknown fit options"):
        fit(y, sem, delta_bic_anomaluos=3.0)


def test_dilation_nuisance_absorbs_a_homogeneous_dilation():
    """Noise-free A b_classical + c r: with the free dilation the classical fit is exact (chi2 = 0, amplitude A,
    kappa2 = 0); without it the dilation is misread; a screened truth plus c r gives back its kappa."""
    from kappamap.fit.search import shell_basis

    R = 11.3
    r = np.arange(1.5, 10.0, 1.0)
    s = np.full(len(r), 0.28)
    sem = np.full(len(r), 1e-4)
    y = 0.002 * shell_basis(r, s, 0.0, R) + 3e-4 * r
    free = fit_profile(r, y, sem, None, R, 0.65, r_spread=s, dilation_nuisance=True)
    fixed = fit_profile(r, y, sem, None, R, 0.65, r_spread=s)
    assert free.chi2_classical < 1e-12 and free.amplitude_classical == pytest.approx(0.002, rel=1e-9)
    assert abs(free.kappa2) < 1e-6 and free.dof_classical == len(r) - 2 and free.dilation_nuisance
    assert fixed.chi2_classical > 100
    screened = 0.002 * shell_basis(r, s, 0.25, R) + 3e-4 * r
    fit = fit_profile(r, screened, sem, None, R, 0.65, r_spread=s, dilation_nuisance=True)
    assert fit.kappa == pytest.approx(0.5, abs=1e-6) and fit.kappa_lo < 0.5 < fit.kappa_hi
