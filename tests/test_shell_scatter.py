"""The between-seed variance of each shell mean in a joint fit (kappamap.fit.shellscatter).

Closed forms: the Paule-Mandel estimate with equal errors is the excess sample variance, and it is
not dominated by one over-precise seed; correct errors add little; a known between-seed variance
is recovered; a common screening signal with seed-to-seed amplitudes is not counted as scatter;
the fit is GLS with the covariance written out.  Real noise: the size study's worst point (N = 2000, FIRE), whose
joint seed-scatter nulls were called screened because two seeds' wall-adjacent shells scatter far
beyond their stated errors.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from kappamap.fit import fit_joint, profile_input
from kappamap.fit.core import ProfileInput, _blocks
from kappamap.fit.search import shell_basis
from kappamap.fit.shellscatter import paule_mandel, shell_scatter, with_shell_variance
from kappamap.models import classical_basis, screened_basis

R_OUT, R_IN = 11.0, 0.55
R = np.arange(1.5, 10.0, 1.0)
SPREAD = np.full(R.size, 0.28)


def _cov(sem: np.ndarray, rho: float = 0.3) -> np.ndarray:
    """Covariance with neighbour correlation ``rho`` decaying geometrically (positive definite)."""
    lag = np.abs(np.subtract.outer(np.arange(sem.size), np.arange(sem.size)))
    return rho ** lag * np.outer(sem, sem)


def _seeds(n: int, rng: np.random.Generator, *, signal=None, boost: dict | None = None,
           amp_spread: float = 0.2) -> list[ProfileInput]:
    sem = 4e-4 * (R / R[0]) ** -1.0
    cov = _cov(sem)
    chol = np.linalg.cholesky(cov)
    shape = classical_basis(R, R_OUT) if signal is None else signal
    out = []
    for _ in range(n):
        noise = chol @ rng.standard_normal(R.size)
        for k, f in (boost or {}).items():
            noise[k] *= f
        amp = 0.05 * (1.0 + amp_spread * rng.uniform(-1, 1))
        out.append(ProfileInput(r=R, d_r=amp * shape / shape[0] + noise, d_r_sem=sem,
                                count=np.full(R.size, 200), cov=cov, r_spread=SPREAD))
    return out


def _scatter(profiles):
    blocks, *_ = _blocks(profiles, R_OUT, R_IN, R_OUT, 10, 1e-3)
    return shell_scatter(blocks, R_OUT), blocks


def test_paule_mandel_with_equal_errors_is_the_excess_sample_variance():
    """Equal within-seed variances v: Q(tau2) = S / (v + tau2) = n - 1 has tau2 = S / (n - 1) - v."""
    rng = np.random.default_rng(2)
    v = np.full((12, 3), 0.5)
    u = rng.normal(0.0, np.array([0.3, 1.0, 2.0]), size=(12, 3))
    expected = np.maximum(0.0, u.var(axis=0, ddof=1) - 0.5)
    np.testing.assert_allclose(paule_mandel(u, v), expected, rtol=1e-5, atol=1e-12)  # bisection: 2e-6
    # too few seeds, and a seed without the shell
    assert np.all(paule_mandel(u[:2], v[:2]) == 0.0)
    u[0, 2] = np.nan
    assert paule_mandel(u, v)[2] == pytest.approx(max(0.0, float(np.var(u[1:, 2], ddof=1)) - 0.5), rel=1e-5)


def test_paule_mandel_is_not_dominated_by_the_most_precise_seed():
    """One seed claims an error 50x smaller than the others: DerSimonian-Laird would see almost no
    excess; Paule-Mandel recovers the true between-seed variance of 1 (200 shells x 8 seeds)."""
    rng = np.random.default_rng(3)
    v = np.full((8, 200), 1.0)
    v[0] = 0.02**2
    u = rng.normal(0.0, np.sqrt(v + 1.0))
    assert float(np.mean(paule_mandel(u, v))) == pytest.approx(1.0, rel=0.2)


def test_correct_errors_add_little():
    rng = np.random.default_rng(3)
    rel = []
    for _ in range(8):
        sc, blocks = _scatter(_seeds(30, rng))
        rel.append(np.mean([np.mean(a / b.whiten.sem ** 2) for a, b in zip(sc.added, blocks)]))
    assert float(np.mean(rel)) < 0.1, rel


def test_recovers_a_known_between_seed_variance_in_one_shell():
    rng = np.random.default_rng(4)
    sem5 = 4e-4 * (R[5] / R[0]) ** -1.0
    profiles = _seeds(300, rng, amp_spread=0.0)
    for p in profiles:  # an extra scatter of 2 stated sigma in shell 5, the same law in every seed
        p.d_r[5] += 2.0 * sem5 * rng.standard_normal()
    sc, blocks = _scatter(profiles)
    added = np.array([a for a in sc.added])
    assert float(np.mean(added[:, 5])) == pytest.approx(4.0 * sem5**2, rel=0.25)
    others = np.delete(added.mean(axis=0), 5) / np.delete(np.array([b.whiten.sem for b in blocks]).mean(axis=0), 5) ** 2
    assert np.all(others < 0.3), others
    assert sc.normalised and sc.max_scale == pytest.approx(5.0, rel=0.3)


def test_common_screening_signal_is_not_scatter():
    """kappa = 0.5 per lj length, amplitudes +-20 % between seeds, at high signal-to-noise."""
    rng = np.random.default_rng(5)
    signal = shell_basis(R, SPREAD, 0.25, R_OUT)
    sc, blocks = _scatter(_seeds(30, rng, signal=signal))
    assert sc.normalised
    rel = np.mean([np.mean(a / b.whiten.sem ** 2) for a, b in zip(sc.added, blocks)])
    assert rel < 0.15, rel


def test_added_variance_is_gls_with_the_covariance_written_out():
    rng = np.random.default_rng(8)
    profiles = _seeds(6, rng, boost={6: 4.0})
    fit = fit_joint(profiles, R_OUT, R_IN)
    sc, blocks = _scatter(profiles)
    assert fit.shell_tau2 == pytest.approx(list(sc.tau2))
    assert fit.shell_scale_max > 1.5
    written = [ProfileInput(r=p.r, d_r=p.d_r, d_r_sem=np.sqrt(np.asarray(p.d_r_sem) ** 2 + a), count=p.count,
                            cov=np.asarray(p.cov) + np.diag(a), r_spread=p.r_spread)
               for p, a in zip(profiles, sc.added)]
    ref = fit_joint(written, R_OUT, R_IN, shell_scatter_variance=False)
    assert fit.delta_bic == pytest.approx(ref.delta_bic, rel=1e-9, abs=1e-9)
    assert fit.kappa2 == pytest.approx(ref.kappa2, rel=1e-9, abs=1e-12)
    assert fit.dilation_tau2 == pytest.approx(ref.dilation_tau2, rel=1e-9, abs=1e-15)
    direct, *_ = _blocks(written, R_OUT, R_IN, R_OUT, 10, 1e-3)
    for a, b in zip(with_shell_variance(blocks, sc.added), direct):
        np.testing.assert_allclose(a.y, b.y, rtol=1e-10)


def test_under_three_seeds_nothing_is_estimated():
    rng = np.random.default_rng(9)
    fit = fit_joint(_seeds(2, rng), R_OUT, R_IN)
    assert fit.shell_tau2 == [] and math.isnan(fit.shell_scale_max)
    single = fit_joint(_seeds(1, rng), R_OUT, R_IN)
    assert single.shell_tau2 == [] and math.isnan(single.shell_scale_max)


WALL_DATA = Path(__file__).parent / "data" / "seed_profiles_wall_n2000.json"


def _real_null_calls(rng: np.random.Generator, patterns: int, **options) -> tuple[int, int]:
    """Screening calls of joint fits on classical truth plus the real seeds' deviations with random signs."""
    seeds = []
    for run in json.loads(WALL_DATA.read_text())["points"][0]["runs"]:
        p, _ = profile_input(run["profile"])
        seeds.append((p, float(run["profile"]["r_out"]), float(run["profile"]["r_in"])))
    truths, resid = [], []
    for p, r_out, r_in in seeds:
        base = fit_joint([p], r_out, r_in)
        t = base.amplitude_classical * shell_basis(np.asarray(p.r), np.asarray(p.r_spread), 0.0, r_out)
        truths.append(t)
        resid.append(np.asarray(p.d_r) - t)
    with warnings.catch_warnings():  # shells no seed can use are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(resid, axis=0)
    n = len(seeds)
    dev = [(e - mean) * math.sqrt(n / (n - 1)) for e in resid]
    r_out = float(np.mean([s[1] for s in seeds]))
    r_in = float(np.mean([s[2] for s in seeds]))
    calls = 0
    for _ in range(patterns):
        signs = rng.choice([-1.0, 1.0], size=n)
        inputs = [type(p)(**{**vars(p), "d_r": t + s * d}) for (p, _, _), t, s, d in zip(seeds, truths, signs, dev)]
        calls += fit_joint(inputs, r_out, r_in, **options).response in ("anomalous", "fast-decay")
    return calls, patterns


def test_real_wall_scatter_does_not_fool_the_joint_fit():
    """N = 2000, FIRE, k_n = 2e5, phi = 0.70, +10 %: 8 real seeds (tests/data).  Their deviations
    with random signs on a classical truth are screened for the joint fit without the per-shell
    scale, and rarely with it (measured: see the assertion messages)."""
    off, n = _real_null_calls(np.random.default_rng(11), 16, shell_scatter_variance=False)
    on, n = _real_null_calls(np.random.default_rng(11), 16)
    assert off >= 8, f"without the shell scale {off} of {n}"
    assert on <= 4, f"with the shell scale {on} of {n}"  # measured: 16 of 16 and 3 of 16


def test_screened_truth_on_real_wall_scatter_is_still_found():
    """The same real deviations around a screened truth (kappa = 0.5 per lj length, each seed's d0):
    the scale must not hide it."""
    rng = np.random.default_rng(12)
    seeds = []
    for run in json.loads(WALL_DATA.read_text())["points"][0]["runs"]:
        p, _ = profile_input(run["profile"])
        seeds.append((p, float(run["profile"]["r_out"]), float(run["profile"]["r_in"])))
    n = len(seeds)
    resid, fits = [], []
    for p, r_out, r_in in seeds:
        base = fit_joint([p], r_out, r_in)
        fits.append(base)
        resid.append(np.asarray(p.d_r) - base.amplitude_classical * shell_basis(
            np.asarray(p.r), np.asarray(p.r_spread), 0.0, r_out))
    with warnings.catch_warnings():  # shells no seed can use are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(resid, axis=0)
    r_out = float(np.mean([s[1] for s in seeds]))
    r_in = float(np.mean([s[2] for s in seeds]))
    found = 0
    for _ in range(8):
        signs = rng.choice([-1.0, 1.0], size=n)
        inputs = []
        for (p, ro, ri), base, e, s in zip(seeds, fits, resid, signs):
            d0 = base.amplitude_classical * float(classical_basis(np.array([ri]), ro)[0])
            raw = shell_basis(np.asarray(p.r), np.asarray(p.r_spread), 0.25, ro)
            at_in = screened_basis(np.array([[ri]]), np.array([[0.25]]), ro)[0, 0]
            truth = d0 * raw / at_in
            inputs.append(type(p)(**{**vars(p), "d_r": truth + s * (e - mean) * math.sqrt(n / (n - 1))}))
        found += fit_joint(inputs, r_out, r_in).response == "anomalous"
    assert found >= 6, f"{found} of 8"
