"""Joint fit of all seeds of a point (fit_joint, phasemap.build_summary) on synthetic profiles."""

import functools
import math

import numpy as np
import pytest

from kappamap.fit import ProfileInput, fit_joint, fit_profile
from kappamap.models import d0_from_amplitude, screened_model
from kappamap.phasemap import RESPONSE_CODES, build_summary

R_OUT = 25.0
R_IN = 0.65
EDGES = np.arange(1.0, 25.0 + 1e-9, 1.0)
R = 0.5 * (EDGES[:-1] + EDGES[1:])
COUNT = np.full(R.shape, 200)


def shell_moments(kappa2, amp):
    """Exact shell means of amp * b(r; kappa2) for uniform density (weight r^2), and r_mean, r_std."""
    mean, r_mean, r_std = _unit_moments(float(kappa2))
    return amp * mean, r_mean, r_std


@functools.lru_cache(maxsize=None)
def _unit_moments(kappa2):
    u = np.linspace(0.0, 1.0, 2001)
    rr = EDGES[:-1, None] + u[None, :] * np.diff(EDGES)[:, None]
    w = rr**2
    norm = np.trapezoid(w, rr, axis=1)
    mean = np.trapezoid(screened_model(rr, 1.0, kappa2, R_OUT) * w, rr, axis=1) / norm
    r_mean = np.trapezoid(rr * w, rr, axis=1) / norm
    r_std = np.sqrt(np.trapezoid((rr - r_mean[:, None]) ** 2 * w, rr, axis=1) / norm)
    return mean, r_mean, r_std


def correlated_cov(sem, rho=0.3):
    idx = np.arange(len(sem))
    return np.outer(sem, sem) * rho ** np.abs(idx[:, None] - idx[None, :])


def amp_of(kappa2, d0=0.04):
    return d0 / d0_from_amplitude(1.0, kappa2, R_IN, R_OUT)


def record(seed, d_r, sem, r_mean, r_std, cov=None, response="quasi-elastic", k_n=1000.0):
    prof = {"r": R.tolist(), "r_mean": r_mean.tolist(), "r_std": r_std.tolist(), "d_r": list(d_r),
            "d_r_sem": list(sem), "count": COUNT.tolist(), "r_out": R_OUT, "r_in": R_IN, "shell_width": 1.0}
    if cov is not None:
        prof["d_r_cov"] = np.asarray(cov).tolist()
    return {"parameters": {"n_atoms": 4000, "k_n": k_n, "phi": 0.65, "drag_ratio": 0.1, "seed": seed},
            "inflation": {"inflation_percent": 10.0, "contacts_changed": 5.0,
                          "contacts_changed_fraction": 0.01 * seed},
            "pack": {"pressure_wall": 1.0, "contact_number": 6.0},
            "fit": {"response": response}, "converged": True, "profile": prof}


def test_noise_free_classical_ensemble_has_no_kappa_bias():
    """The ensemble goes through the same shell-spread model as a run: kappa2 = 0 on exact data.

    Fitting the seed mean at r_mean without r_std (the path this replaces) is
    biased (here by -0.003 lj length^-2, and called fast-decay; -0.01 to -0.02
    on real runs); the test shows that the bias is present in that path and
    gone in the joint fit.
    """
    mean, r_mean, r_std = shell_moments(0.0, amp_of(0.0))
    sem = 1e-7 * 10.0 / R
    records = [record(s, mean, sem, r_mean, r_std) for s in (1, 2, 3)]
    summary = build_summary(records)
    k2 = float(summary.kappa2.squeeze())
    old = fit_profile(r_mean, mean, sem, COUNT, R_OUT, R_IN)
    assert old.kappa2 < -0.002  # the bias of the point evaluation
    # what is left is the 4th-moment term of the two-point shell quadrature
    assert abs(k2) < 0.2 * abs(old.kappa2), (k2, old.kappa2)


def _joint_draws(kappa2, n, seed, n_seeds=4, amp_spread=0.0, shared=False, use_cov=True, sem_scale=2e-3):
    rng = np.random.default_rng(seed)
    sem = sem_scale / R
    cov = correlated_cov(sem)
    chol = np.linalg.cholesky(cov)
    out = []
    for _ in range(n):
        profiles = []
        for _ in range(n_seeds):
            amp = amp_of(kappa2) * (1.0 + amp_spread * rng.standard_normal())
            mean, r_mean, r_std = shell_moments(kappa2, amp)
            y = mean + chol @ rng.standard_normal(R.shape)
            profiles.append(ProfileInput(r=r_mean, d_r=y, d_r_sem=sem, count=COUNT,
                                         cov=cov if use_cov else None, r_spread=r_std))
        out.append(fit_joint(profiles, R_OUT, R_IN, shared_amplitude=shared, inflate_errors=False))
    return out


def test_joint_interval_coverage_and_parameter_count():
    """4 seeds with correlated noise, kappa = 0.5: [kappa_lo, kappa_hi] covers ~68 %; the
    screened model has one parameter more than the classical one (per-seed amplitudes)."""
    fits = _joint_draws(0.25, n=150, seed=1)
    cover = np.mean([f.kappa_lo <= 0.5 <= f.kappa_hi for f in fits])
    assert 0.56 <= cover <= 0.80, cover
    f = fits[0]
    assert (f.n_seeds, f.n_seeds_used, f.n_params_classical, f.n_params_screened) == (4, 4, 4, 5)
    assert f.n_shells == 4 * len(R) and f.dof_screened == 4 * len(R) - 5
    assert f.delta_bic == pytest.approx(f.likelihood_ratio - math.log(f.n_shells))
    assert f.response == "anomalous" and f.covariance == "full" and len(f.amplitudes) == 4
    # four seeds constrain kappa about twice as well as one
    one = _joint_draws(0.25, n=30, seed=2, n_seeds=1)
    four = _joint_draws(0.25, n=30, seed=2, n_seeds=4)
    width = lambda fs: np.median([x.kappa_hi - x.kappa_lo for x in fs])  # noqa: E731
    assert 1.5 < width(one) / width(four) < 2.6


def test_shared_amplitude_is_biased_when_amplitudes_scatter():
    """Seed amplitudes scattering by 20 %: a shared amplitude misfits (chi2/dof >> 1), per-seed does not."""
    per_seed = _joint_draws(0.25, n=20, seed=3, amp_spread=0.2, sem_scale=2e-4)
    shared = _joint_draws(0.25, n=20, seed=3, amp_spread=0.2, shared=True, sem_scale=2e-4)
    assert np.median([f.chi2_red_screened for f in per_seed]) < 1.5
    assert np.median([f.chi2_red_screened for f in shared]) > 3.0
    assert shared[0].n_params_screened == 2 and shared[0].amplitude_model == "shared"
    # equal amplitudes: the shared fit is as good and tighter or equal
    eq_shared = _joint_draws(0.25, n=20, seed=4, shared=True, sem_scale=2e-4)
    assert np.median([f.chi2_red_screened for f in eq_shared]) < 1.5


def test_joint_fit_fallbacks_never_raise():
    mean, r_mean, r_std = shell_moments(0.25, amp_of(0.25))
    sem = 2e-3 / R
    good = ProfileInput(r=r_mean, d_r=mean, d_r_sem=sem, count=COUNT, r_spread=r_std)
    nan = ProfileInput(r=R, d_r=np.full(R.shape, np.nan), d_r_sem=sem, count=COUNT)
    zeros = ProfileInput(r=R, d_r=np.zeros(R.shape), d_r_sem=np.zeros(R.shape), count=COUNT)
    singular = ProfileInput(r=r_mean, d_r=mean, d_r_sem=sem, count=COUNT, r_spread=r_std,
                            cov=np.outer(sem, sem))
    res = fit_joint([good, nan, zeros, singular], R_OUT, R_IN)
    assert res.n_seeds == 4 and res.n_seeds_used == 2
    assert "seed 1" in res.notes and "seed 2" in res.notes
    assert "seed 3" in res.cov_regularisation and "floored" in res.cov_regularisation
    assert res.covariance == "mixed" and math.isfinite(res.kappa)
    none = fit_joint([nan, zeros], R_OUT, R_IN)
    assert none.response == "undetermined" and "no seed" in none.reason
    empty = fit_joint([], R_OUT, R_IN)
    assert empty.response == "undetermined" and empty.reason


def test_summary_classes_fractions_and_flags():
    """fast-decay is its own class: counted in its own fraction, not in the anomalous one."""
    mean, r_mean, r_std = shell_moments(0.25, amp_of(0.25))
    sem = 2e-4 / R
    rng = np.random.default_rng(9)
    cov = correlated_cov(sem)
    responses = ["anomalous", "fast-decay", "fast-decay", "quasi-elastic"]
    records = [record(s, mean + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape), sem, r_mean, r_std,
                      cov=cov, response=resp) for s, resp in enumerate(responses)]
    records.append(record(0, mean, sem, r_mean, r_std, k_n=2000.0))  # a point without covariance
    summary = build_summary(records)
    point = summary.sel(k_n=1000.0).squeeze()
    assert float(point.anomalous_fraction) == 0.25
    assert float(point.fast_decay_fraction) == 0.5
    assert float(point.quasi_elastic_fraction) == 0.25
    assert int(point.response) == RESPONSE_CODES["anomalous"]
    # the spread of the seeds' contact changes (seeds 0-3 record 0.01 * seed)
    assert float(point.contacts_changed_fraction_min) == 0.0
    assert float(point.contacts_changed_fraction_max) == pytest.approx(0.03)
    assert summary["contacts_changed_fraction_max"].attrs["units"] == "dimensionless"
    assert float(point.kappa_lo) <= 0.5 <= float(point.kappa_hi)
    assert float(point.kappa_lo) < float(point.kappa) < float(point.kappa_hi)
    assert int(point.fit_covariance) == 1 and int(point.n_seeds) == 4
    other = summary.sel(k_n=2000.0).squeeze()
    assert int(other.fit_covariance) == 0 and "no d_r_cov" in str(other.fit_notes.values)
    assert summary.response.attrs["flag_meanings"] == "quasi-elastic anomalous undetermined fast-decay"
    np.testing.assert_array_equal(summary.response.attrs["flag_values"], [0, 1, 2, 3])
    for name in ("kappa_lo", "kappa_hi", "likelihood_ratio", "fast_decay_fraction"):
        assert summary[name].attrs["units"], name


def _brute_force(profiles, r_out, r_in, tau2=float("nan"), scale_shells=False):
    """Reference search: the same profile chi2 on a grid 8x finer, scipy's bounded minimiser around
    every grid minimum, and brentq for the interval ends (tolerances 1e-12); ``tau2`` the between-seed
    dilation variance (NaN: none); ``scale_shells`` adds the between-seed variance of each shell."""
    from scipy.optimize import brentq, minimize_scalar

    from kappamap.fit import search
    from kappamap.fit.core import _blocks
    from kappamap.fit.dilation import with_dilation_variance
    from kappamap.fit.shellscatter import shell_scatter, with_shell_variance

    blocks = _blocks(profiles, r_out, r_in, r_out, 10, 1e-3)[0]
    if scale_shells:
        blocks = with_shell_variance(blocks, shell_scatter(blocks, r_out).added)
    blocks = with_dilation_variance(blocks, tau2)
    problem = search.Problem(blocks=blocks, r_out=r_out)
    lo2, hi2 = search.default_bounds([b.x for b in blocks])
    grid = np.union1d(np.linspace(-math.sqrt(-lo2), math.sqrt(hi2), 8 * int(math.ceil(
        2 * math.sqrt(hi2) / (0.1 / r_out))) + 1), [0.0])
    chi = problem.fit(search.signed_kappa2(grid))[0]

    def f(s):
        return problem.chi2_at(float(search.signed_kappa2(s)))

    i = int(np.argmin(chi))
    opt = minimize_scalar(f, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    s_best, c_best = (opt.x, opt.fun) if opt.fun < min(chi[i], f(0.0)) else (
        (0.0, f(0.0)) if f(0.0) <= chi[i] else (grid[i], chi[i]))
    n = problem.n_data
    scale2 = max(1.0, c_best / (n - len(blocks) - 1))
    thr = c_best + scale2
    inside = np.flatnonzero(chi <= thr)
    left, right = min(s_best, grid[inside[0]]), max(s_best, grid[inside[-1]])
    outer_lo, outer_hi = grid[grid < left], grid[grid > right]
    s_lo = brentq(lambda s: f(s) - thr, outer_lo[-1], left, xtol=1e-12) if len(outer_lo) else None
    s_hi = brentq(lambda s: f(s) - thr, right, outer_hi[0], xtol=1e-12) if len(outer_hi) else None
    return s_best, s_lo, s_hi, c_best  # None: the interval reaches the search range


def test_fast_search_equals_brute_force_on_real_profiles():
    """The vectorised search (grid, two-pass refinement, batched interval ends) against a brute-force
    reference, on the real seed profiles of tests/data (N = 4000, 8 seeds): every seed alone and the
    joint fit of all 8."""
    import json
    from pathlib import Path

    from kappamap.fit import profile_input

    data = json.loads((Path(__file__).parent / "data" / "seed_profiles_n4000.json").read_text())
    profiles = [profile_input(run["profile"])[0] for run in data["runs"]]
    r_out, r_in = data["runs"][0]["profile"]["r_out"], data["runs"][0]["profile"]["r_in"]
    for group in [[p] for p in profiles] + [profiles]:
        fit = fit_joint(group, r_out, r_in)
        s_best, s_lo, s_hi, c_best = _brute_force(group, r_out, r_in, fit.dilation_tau2, len(group) > 1)
        assert (fit.dilation_tau2 > 0) if len(group) > 1 else math.isnan(fit.dilation_tau2)
        assert (fit.shell_scale_max > 1) if len(group) > 1 else math.isnan(fit.shell_scale_max)
        assert fit.chi2_screened == pytest.approx(c_best, rel=1e-9, abs=1e-9)
        assert math.copysign(fit.kappa, fit.kappa2) == pytest.approx(s_best, abs=1e-6)
        assert fit.kappa_interval_at_bound == (s_lo is None or s_hi is None)
        for value, ref in ((fit.kappa2_lo, s_lo), (fit.kappa2_hi, s_hi)):
            if ref is not None:
                assert math.copysign(math.sqrt(abs(value)), value) == pytest.approx(ref, abs=1e-7)


def test_closed_form_basis_equals_spherical_bessel_functions():
    from scipy.special import spherical_jn, spherical_yn

    from kappamap.models import screened_basis

    r = np.linspace(0.5, R_OUT - 0.1, 300)
    for k in (0.1, 0.3, 0.8, 1.5, 3.0):
        ref = 3 * k * R_OUT**2 * (spherical_jn(1, k * r) * spherical_yn(1, k * R_OUT)
                                  - spherical_yn(1, k * r) * spherical_jn(1, k * R_OUT))
        np.testing.assert_allclose(screened_basis(r, k * k, R_OUT), ref, rtol=1e-9,
                                   atol=1e-12 * np.abs(ref).max())


def test_old_records_with_negative_kappa2_count_as_fast_decay():
    from kappamap.phasemap import record_response

    assert record_response({"fit": {"response": "anomalous", "kappa2": -0.3}}) == "fast-decay"
    assert record_response({"fit": {"response": "anomalous", "kappa2": 0.3}}) == "anomalous"
    assert record_response({"fit": {"response": "quasi-elastic", "kappa2": -0.01}}) == "quasi-elastic"
    assert record_response({"fit": {}}) == "undetermined"


def test_joint_screening_call_must_not_hinge_on_one_seed():
    """Seven classical seeds and one with a strong screened deviation: the joint fit alone would call
    the point anomalous; without that seed the others are quasi-elastic, so the joint call is undetermined.
    The test that the seeds agree on kappa (tests/test_heterogeneity.py) catches the same seed on its own."""
    rng = np.random.default_rng(5)
    sem = 2e-3 / R
    cov = correlated_cov(sem)
    chol = np.linalg.cholesky(cov)
    profiles = []
    for i in range(8):
        kappa2 = 0.09 if i == 3 else 0.0
        mean, r_mean, r_std = shell_moments(kappa2, amp_of(kappa2))
        profiles.append(ProfileInput(r=r_mean, r_spread=r_std, count=COUNT, d_r=mean + chol @ rng.standard_normal(R.shape),
                                     d_r_sem=sem, cov=cov))
    plain = fit_joint(profiles, R_OUT, R_IN, leave_one_seed_out=False, seeds_agree_check=False)
    robust = fit_joint(profiles, R_OUT, R_IN, seeds_agree_check=False)
    alone = fit_joint(profiles[:3] + profiles[4:], R_OUT, R_IN)
    assert plain.response == "anomalous" and alone.response != "anomalous"
    assert robust.response == "undetermined" and "only with seed 3" in robust.reason
    assert robust.refused_by == "leave-one-seed-out" and plain.refused_by == ""
    assert len(robust.leave_one_seed_out) == 8
    named = fit_joint(profiles, R_OUT, R_IN, seeds_agree_check=False, seed_labels=[101 + i for i in range(8)])
    assert "only with seed 104:" in named.reason  # the seed's number, not its position
    with pytest.raises(ValueError, match="seed_labels"):
        fit_joint(profiles, R_OUT, R_IN, seed_labels=[1, 2])
    default = fit_joint(profiles, R_OUT, R_IN)
    assert default.response == "undetermined" and "disagree on kappa" in default.reason
    assert default.refused_by == "seeds-disagree"
    # eight screened seeds stay anomalous without any one of them
    screened = [ProfileInput(r=r_mean, r_spread=r_std, count=COUNT, d_r=shell_moments(0.09, amp_of(0.09))[0]
                             + chol @ rng.standard_normal(R.shape), d_r_sem=sem, cov=cov) for _ in range(8)]
    kept = fit_joint(screened, R_OUT, R_IN)
    assert kept.response == "anomalous" and kept.refused_by == ""


@pytest.mark.parametrize("kappa2", [0.0, 0.09, 0.25])
def test_evidence_only_refit_has_the_full_fits_evidence_and_class(kappa2):
    """The leave-one-seed-out refits skip the interval, d0 and the agreement test: what they keep is
    what the full fit computes, value for value."""
    rng = np.random.default_rng(11)
    sem = 2e-3 / R
    cov = correlated_cov(sem)
    chol = np.linalg.cholesky(cov)
    mean, r_mean, r_std = shell_moments(kappa2, amp_of(kappa2))
    profiles = [ProfileInput(r=r_mean, r_spread=r_std, count=COUNT, d_r=mean + chol @ rng.standard_normal(R.shape),
                             d_r_sem=sem, cov=cov) for _ in range(5)]
    full = fit_joint(profiles, R_OUT, R_IN, leave_one_seed_out=False, seeds_agree_check=False)
    quick = fit_joint(profiles, R_OUT, R_IN, leave_one_seed_out=False, seeds_agree_check=False,
                      evidence_only=True)
    for name in ("response", "reason", "kappa", "kappa2", "delta_bic", "snr", "chi2_classical", "chi2_screened",
                 "amplitudes", "error_scale", "kappa_at_bound", "shell_tau2", "dilation_tau2"):
        assert getattr(quick, name) == getattr(full, name), name
    assert math.isfinite(full.kappa_hi) and math.isnan(quick.kappa_hi) and math.isnan(quick.d0_err)
    assert math.isnan(quick.kappa_heterogeneity_p)
    # and the refits of a full fit are those evidence-only fits
    checked = fit_joint(profiles, R_OUT, R_IN, seeds_agree_check=False)
    assert bool(checked.leave_one_seed_out) == (kappa2 > 0.0)  # a screening call is checked seed by seed
    if checked.leave_one_seed_out:
        first = fit_joint(profiles[1:], R_OUT, R_IN, leave_one_seed_out=False, seeds_agree_check=False)
        assert checked.leave_one_seed_out[0] == {"seed": 0, "response": first.response,
                                                 "delta_bic": first.delta_bic, "kappa": first.kappa}


def test_unconverged_and_unjammed_seeds_are_flagged_and_never_fitted():
    """A seed whose relaxation stopped early, or whose packing is not jammed, stays in the map
    with its stop reason and flags but enters neither the joint fit, nor the class fractions,
    nor the crossover.  Its profile here is strongly screened: fitted, it would change kappa."""
    from kappamap.phasemap import build_crossover, build_phase_map, exclusion_reason

    sem = 2e-4 / R
    rng = np.random.default_rng(3)
    cov = correlated_cov(sem)
    classical, r_mean, r_std = shell_moments(0.0, amp_of(0.0))
    screened, _, _ = shell_moments(1.0, amp_of(1.0))

    def draw(mean):
        return mean + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape)

    good = [record(s, draw(classical), sem, r_mean, r_std, cov=cov) for s in range(4)]
    for r in good:
        r["pack"].update(jammed=True, stop_reason="force tolerance", converged=True)
        r["inflation"].update(stop_reason="force tolerance", converged=True)
    stalled = record(10, draw(screened), sem, r_mean, r_std, cov=cov, response="anomalous")
    stalled["converged"] = False
    stalled["pack"].update(jammed=True, stop_reason="force tolerance", converged=True)
    stalled["inflation"].update(stop_reason="max iterations", converged=False)
    loose = record(11, draw(screened), sem, r_mean, r_std, cov=cov, response="anomalous")
    loose["pack"].update(jammed=False, stop_reason="force tolerance", converged=True, pressure_wall=1e-9)
    loose["inflation"].update(stop_reason="force tolerance", converged=True)

    assert exclusion_reason(good[0]) == ""
    assert exclusion_reason(stalled) == "not converged (inflation: max iterations)"
    assert exclusion_reason(loose) == "packing not jammed"

    point = build_summary([*good, stalled, loose]).squeeze()
    alone = build_summary(good).squeeze()
    assert int(point.n_seeds) == 6 and int(point.n_seeds_excluded) == 2
    assert float(point.kappa2) == pytest.approx(float(alone.kappa2), rel=1e-9)
    assert float(point.anomalous_fraction) == 0.0 and float(point.quasi_elastic_fraction) == 1.0
    assert float(point.converged_fraction) == pytest.approx(5 / 6)
    assert float(point.jammed_fraction) == pytest.approx(5 / 6)
    assert float(point.pressure) == 1.0  # the unjammed packing's pressure is not averaged in
    notes = str(point.fit_notes.values)
    assert "2 of 6 seeds left out" in notes and "max iterations" in notes and "not jammed" in notes

    runs = build_phase_map([*good, stalled, loose])
    assert str(runs.stop_reason.sel(seed=10).squeeze().values) == "max iterations"
    assert int(runs.fitted.sel(seed=10).squeeze()) == 0 and int(runs.fitted.sel(seed=0).squeeze()) == 1
    assert int(runs.jammed.sel(seed=11).squeeze()) == 0
    assert str(runs.excluded_reason.sel(seed=11).squeeze().values) == "packing not jammed"
    assert int(runs.response.sel(seed=10).squeeze()) == RESPONSE_CODES["anomalous"]  # its own fit is kept

    crossover = build_crossover([*good, stalled, loose]).squeeze()
    assert int(crossover.p_star_runs) == 4


def test_a_point_without_any_fitted_seed_is_undetermined_not_an_error():
    sem = 2e-4 / R
    mean, r_mean, r_std = shell_moments(0.0, amp_of(0.0))
    stalled = record(0, mean, sem, r_mean, r_std)
    stalled["converged"] = False
    stalled["pack"].update(stop_reason="max iterations", converged=False)
    point = build_summary([stalled, record(1, mean, sem, r_mean, r_std, k_n=2000.0)]).sel(k_n=1000.0).squeeze()
    assert int(point.response) == RESPONSE_CODES["undetermined"]
    assert not np.isfinite(float(point.kappa2)) and not np.isfinite(float(point.anomalous_fraction))
    assert "1 of 1 seeds left out" in str(point.fit_notes.values)
