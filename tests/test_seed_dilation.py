"""The between-seed dilation variance and the jackknife interval of joint fits (kappamap.fit.dilation).

Closed forms and synthetic data with a known answer: the whitened random effect
against generalised least squares with the covariance written out, the
DerSimonian-Laird estimate against a known between-seed variance, and the
interval coverage of joint fits whose seeds scatter more than their stated
errors say.  The false-alarm rate on the real seeds' own scatter is in
tests/test_seed_injection.py.
"""

import math

import numpy as np
import pytest

from kappamap.fit import ProfileInput, fit_joint
from kappamap.fit.core import _blocks
from kappamap.fit.dilation import dilation_scatter, with_dilation_variance
from kappamap.fit.search import Problem, shell_basis, signed_kappa2

R_OUT = 11.3
R_IN = 0.65
R = np.arange(1.5, 10.6, 1.0)
SPREAD = np.full(R.shape, 0.28)
COUNT = np.full(R.shape, 200)


def _cov(sem, rho=0.3):
    idx = np.arange(len(sem))
    return np.outer(sem, sem) * rho ** np.abs(idx[:, None] - idx[None, :])


SEM = 2e-4 * (R / R[0]) ** -1.0
COV = _cov(SEM)
CHOL = np.linalg.cholesky(COV)
AMP = 0.002


def _seed(rng, kappa2=0.0, c=0.0, noise_scale=1.0, amp=AMP):
    y = amp * shell_basis(R, SPREAD, kappa2, R_OUT) + c * R + noise_scale * CHOL @ rng.standard_normal(R.shape)
    return ProfileInput(r=R, d_r=y, d_r_sem=SEM, count=COUNT, cov=COV, r_spread=SPREAD)


def test_random_effect_equals_gls_with_the_covariance_written_out():
    """chi2 and amplitudes of the whitened random effect = GLS under C_i + tau2 r r^T, for every kappa2."""
    rng = np.random.default_rng(1)
    profiles = [_seed(rng, c=c) for c in (3e-5, -2e-5, 1e-5, 0.0)]
    blocks = _blocks(profiles, R_OUT, R_IN, R_OUT, 10, 1e-3)[0]
    tau2 = 4e-10
    problem = Problem(blocks=with_dilation_variance(blocks, tau2), r_out=R_OUT)
    s = np.array([-0.4, -0.1, 0.0, 0.2, 0.5, 0.9])
    chi2, amps = problem.fit(signed_kappa2(s))
    for m, k2 in enumerate(signed_kappa2(s)):
        total = 0.0
        for j, p in enumerate(profiles):
            cinv = np.linalg.inv(COV + tau2 * np.outer(R, R))
            b = shell_basis(R, SPREAD, k2, R_OUT)
            a = (b @ cinv @ p.d_r) / (b @ cinv @ b)
            res = p.d_r - a * b
            total += res @ cinv @ res
            assert amps[m, j] == pytest.approx(a, rel=1e-8)
        assert chi2[m] == pytest.approx(total, rel=1e-9)
    # tau2 = 0 leaves the problem unchanged
    plain = Problem(blocks=blocks, r_out=R_OUT).fit(signed_kappa2(s))[0]
    np.testing.assert_allclose(Problem(blocks=with_dilation_variance(blocks, 0.0), r_out=R_OUT).fit(
        signed_kappa2(s))[0], plain, rtol=1e-12)


def test_dersimonian_laird_recovers_a_known_between_seed_variance():
    rng = np.random.default_rng(2)
    c_sd = 3e-5
    profiles = [_seed(rng, c=c_sd * rng.standard_normal()) for _ in range(400)]
    blocks = _blocks(profiles, R_OUT, R_IN, R_OUT, 10, 1e-3)[0]
    est = dilation_scatter(blocks, R_OUT)
    assert est.tau2 == pytest.approx(c_sd**2, rel=0.2)
    assert est.n_seeds == 400 and len(est.c) == 400
    # the stated errors of c_i are right: without extra scatter Q is about k - 1 and tau2 small
    quiet = dilation_scatter(_blocks([_seed(rng) for _ in range(400)], R_OUT, R_IN, R_OUT, 10, 1e-3)[0], R_OUT)
    assert abs(quiet.q - 399) < 4 * math.sqrt(2 * 399)
    assert quiet.tau2 < 0.05 * c_sd**2
    # a dilation common to all seeds is not scatter
    common = dilation_scatter(_blocks([_seed(rng, c=c_sd) for _ in range(400)], R_OUT, R_IN, R_OUT, 10, 1e-3)[0],
                              R_OUT)
    assert common.tau2 < 0.05 * c_sd**2
    assert np.mean(common.c) == pytest.approx(c_sd, rel=0.05)


def test_jackknife_interval_covers_when_the_stated_errors_are_three_times_too_small():
    """Screened truth (kappa = 0.5), 8 seeds whose real noise is 3x their stated errors: the
    profile-likelihood interval with the stated errors covers rarely; the jackknife over seeds
    covers about 68 %; the profile-likelihood interval no longer under-covers once the per-shell
    scale from the seeds' scatter (kappamap.fit.shellscatter) has scaled the errors up."""
    rng = np.random.default_rng(4)
    pl, jk, scaled = [], [], []
    for _ in range(50):
        profiles = [_seed(rng, kappa2=0.25, noise_scale=3.0, amp=AMP * (1 + 0.1 * rng.standard_normal()))
                    for _ in range(8)]
        fit = fit_joint(profiles, R_OUT, R_IN, inflate_errors=False)
        assert fit.response == "anomalous" and fit.kappa_interval_method == "jackknife over seeds"
        jk.append(fit.kappa_lo <= 0.5 <= fit.kappa_hi)
        # the profile-likelihood interval of the same fit, without the leave-one-seed-out refits
        plain = fit_joint(profiles, R_OUT, R_IN, inflate_errors=False, leave_one_seed_out=False,
                          shell_scatter_variance=False)
        assert plain.kappa_interval_method == "profile likelihood" and math.isnan(plain.kappa_jackknife_err)
        pl.append(plain.kappa_lo <= 0.5 <= plain.kappa_hi)
        rescaled = fit_joint(profiles, R_OUT, R_IN, inflate_errors=False, leave_one_seed_out=False)
        assert rescaled.shell_scale_max > 4
        scaled.append(rescaled.kappa_lo <= 0.5 <= rescaled.kappa_hi)
    assert np.mean(pl) < 0.45, np.mean(pl)
    assert np.mean(scaled) >= 0.6, np.mean(scaled)  # measured 0.96: conservative, not under-covering
    assert 0.5 <= np.mean(jk) <= 0.85, np.mean(jk)
