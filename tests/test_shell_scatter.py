"""The per-shell error scale of a joint fit from the seeds' own scatter (kappamap.fit.shellscatter).

Closed forms: the ratio is 1 for correct errors and recovers a known excess; a common screening
signal with seed-to-seed amplitudes is not counted as scatter; the rescaled fit is GLS with the
scaled covariance written out.  Real noise: the size study's worst point (N = 2000, FIRE), whose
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
from kappamap.fit.shellscatter import shell_scatter, with_shell_scale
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


def _scatter(profiles, **kw):
    blocks, *_ = _blocks(profiles, R_OUT, R_IN, R_OUT, 10, 1e-3)
    return shell_scatter(blocks, R_OUT, **kw), blocks


def test_ratio_is_one_for_correct_errors():
    rng = np.random.default_rng(3)
    ratios = np.array([_scatter(_seeds(30, rng), prior_dof=0)[0].ratio for _ in range(8)])
    # 8 x 29 degrees of freedom per shell: sampling error about 0.09
    assert np.all(np.abs(ratios.mean(axis=0) - 1.0) < 0.3), ratios.mean(axis=0)
    assert abs(ratios.mean() - 1.0) < 0.1, ratios.mean()


def test_ratio_recovers_a_known_excess_in_one_shell():
    rng = np.random.default_rng(4)
    sc, _ = _scatter(_seeds(300, rng, boost={5: 3.0}), prior_dof=0)
    ratio = np.asarray(sc.ratio)
    assert 9.0 * 0.75 < ratio[5] < 9.0 * 1.25, ratio
    others = np.delete(ratio, 5)
    assert np.all(others < 2.0), ratio  # the seeds' own fits (amplitude, dilation) leak some of it elsewhere


def test_common_screening_signal_is_not_scatter():
    """kappa = 0.5 per lj length, amplitudes +-20 % between seeds, at high signal-to-noise."""
    rng = np.random.default_rng(5)
    signal = shell_basis(R, SPREAD, 0.25, R_OUT)
    sc, _ = _scatter(_seeds(30, rng, signal=signal), prior_dof=0)
    assert float(np.mean(sc.ratio)) < 1.3, sc.ratio
    assert sc.max_scale < 2.0, sc.scale


def test_prior_keeps_few_seeds_near_the_stated_errors():
    rng = np.random.default_rng(6)
    strong = [_scatter(_seeds(3, rng), prior_dof=26.0)[0].max_scale for _ in range(20)]  # an option
    raw = [_scatter(_seeds(3, rng), prior_dof=0.0)[0].max_scale for _ in range(20)]
    assert max(strong) < 1.6 < max(raw), (max(strong), max(raw))
    assert all(s >= 1.0 for s in strong + raw)


def test_scaled_fit_is_gls_with_the_scaled_covariance_written_out():
    rng = np.random.default_rng(8)
    profiles = _seeds(6, rng, boost={6: 4.0})
    fit = fit_joint(profiles, R_OUT, R_IN)
    sc, blocks = _scatter(profiles)
    assert fit.shell_scale == pytest.approx(list(sc.scale))
    assert fit.shell_scale_max > 1.5
    scaled = []
    for p, s in zip(profiles, sc.per_block):
        f = np.sqrt(s)
        scaled.append(ProfileInput(r=p.r, d_r=p.d_r, d_r_sem=np.asarray(p.d_r_sem) * f, count=p.count,
                                   cov=np.asarray(p.cov) * np.outer(f, f), r_spread=p.r_spread))
    written = fit_joint(scaled, R_OUT, R_IN, shell_scatter_variance=False)
    assert fit.delta_bic == pytest.approx(written.delta_bic, rel=1e-9, abs=1e-9)
    assert fit.kappa2 == pytest.approx(written.kappa2, rel=1e-9, abs=1e-12)
    assert fit.dilation_tau2 == pytest.approx(written.dilation_tau2, rel=1e-9, abs=1e-15)
    # and the blocks' whitened data are those of the scaled covariance
    direct, *_ = _blocks(scaled, R_OUT, R_IN, R_OUT, 10, 1e-3)
    for a, b in zip(with_shell_scale(blocks, sc.per_block), direct):
        np.testing.assert_allclose(a.y, b.y, rtol=1e-10)


def test_under_three_seeds_nothing_is_estimated():
    rng = np.random.default_rng(9)
    fit = fit_joint(_seeds(2, rng), R_OUT, R_IN)
    assert fit.shell_scale == [] and math.isnan(fit.shell_scale_max)
    single = fit_joint(_seeds(1, rng), R_OUT, R_IN)
    assert single.shell_scale == [] and math.isnan(single.shell_scale_max)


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
