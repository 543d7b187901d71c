"""The test that the seeds of a point agree on kappa (kappamap.fit.heterogeneity), on synthetic profiles."""

import math

import numpy as np
from scipy.stats import chi2 as chi2_law

from kappamap.fit import ProfileInput, fit_joint, fit_profile
from test_ensemble_fit import COUNT, R_IN, R_OUT, amp_of, correlated_cov, shell_moments

#: no seed-estimated variance and no error inflation: the stated covariance is exact here
EXACT = dict(shell_scatter_variance=False, dilation_scatter_variance=False, inflate_errors=False,
             leave_one_seed_out=False)


def _seed(kappa2, rng, sem_scale=2e-3, d0=0.04):
    mean, r_mean, r_std = shell_moments(kappa2, amp_of(kappa2, d0))
    sem = sem_scale / r_mean
    cov = correlated_cov(sem)
    d_r = mean + np.linalg.cholesky(cov) @ rng.standard_normal(len(sem))
    return ProfileInput(r=r_mean, d_r=d_r, d_r_sem=sem, count=COUNT, cov=cov, r_spread=r_std)


def test_q_is_the_likelihood_ratio_of_one_kappa_against_one_per_seed():
    """Brute force: Q = joint chi2 minus the sum of each seed's own best screened chi2 (single fits)."""
    rng = np.random.default_rng(3)
    seeds = [_seed(k2, rng) for k2 in (0.25, 0.25, 0.64, 0.0)]
    joint = fit_joint(seeds, R_OUT, R_IN, **EXACT)
    own = [fit_profile(p.r, p.d_r, p.d_r_sem, p.count, R_OUT, R_IN, cov=p.cov, r_spread=p.r_spread,
                       inflate_errors=False) for p in seeds]
    brute = joint.chi2_screened - sum(f.chi2_screened for f in own)
    assert joint.kappa_heterogeneity_dof == 3
    # the seeds' own minima come from the joint grid and a parabola: a little above the single fits' refined ones
    q = joint.kappa_heterogeneity_q
    assert brute - 0.01 * len(seeds) <= q <= brute + 1e-9, (q, brute)
    assert math.isclose(joint.kappa_heterogeneity_p, float(chi2_law.sf(joint.kappa_heterogeneity_q, 3)), rel_tol=1e-9)


def test_q_follows_chi2_with_seeds_minus_one_dof_when_the_seeds_share_kappa():
    """Gaussian noise with the stated covariance, one kappa for all 4 seeds: Q ~ chi2(3)."""
    rng = np.random.default_rng(11)
    q = np.array([fit_joint([_seed(0.25, rng) for _ in range(4)], R_OUT, R_IN, **EXACT).kappa_heterogeneity_q
                  for _ in range(150)])
    # mean 3 (sd of the mean 0.2); the tail at p < 0.05 holds 5 % (+- 1.8 %)
    assert 2.4 <= q.mean() <= 3.6, q.mean()
    assert np.mean(q > chi2_law.isf(0.05, 3)) <= 0.10


def test_seeds_of_two_kinds_make_a_joint_screening_call_undetermined():
    """Two seeds screened (kappa = 0.8 per lj length), two classical, strong signal: the joint fit finds
    screening, but no single kappa describes the seeds, so the call is not made; without the check it is."""
    rng = np.random.default_rng(5)
    seeds = [_seed(0.64, rng, sem_scale=5e-4), _seed(0.64, rng, sem_scale=5e-4),
             _seed(0.0, rng, sem_scale=5e-4), _seed(0.0, rng, sem_scale=5e-4)]
    unchecked = fit_joint(seeds, R_OUT, R_IN, seeds_agree_check=False)
    checked = fit_joint(seeds, R_OUT, R_IN)
    assert unchecked.response == "anomalous", unchecked.reason
    assert checked.kappa_heterogeneity_p < 1e-6
    assert checked.response == "undetermined"
    assert "disagree on kappa" in checked.reason


def test_one_seed_and_shared_amplitude_have_no_test():
    rng = np.random.default_rng(2)
    single = fit_joint([_seed(0.25, rng)], R_OUT, R_IN)
    shared = fit_joint([_seed(0.25, rng) for _ in range(3)], R_OUT, R_IN, shared_amplitude=True)
    for res in (single, shared):
        assert math.isnan(res.kappa_heterogeneity_q) and res.kappa_heterogeneity_dof == 0
