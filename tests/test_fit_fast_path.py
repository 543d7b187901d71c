"""The joint fit's fast path gives the numbers of a straightforward computation.

The reference below is the joint fit as it was written before it was optimised for the
aggregation of 10^4 runs (``bench/bench_aggregation.py``): the screened basis from a sine
and a cosine (elementwise, no table path), the two series in separate Horner loops, the
whitener of every seed on its own (regularisation, scipy's Cholesky factor, its inverse),
each seed's own classical fit in a loop with its hat matrix written out for the dilation
scatter, and the d0 error from the explicit Jacobian.  (The between-seed shell variance,
:mod:`kappamap.fit.shellscatter`, has no fast path; tests/test_shell_scatter.py checks it.)  The test swaps those in for the package's
functions and compares every number of ``FitResult.to_dict()``: on the real seed profiles
of tests/data (all seeds, subsets, one seed, per-seed and shared amplitudes, and a rule that
calls every point anomalous, so the leave-one-seed-out refits and the jackknife run too),
and on synthetic points that reach both branches of the basis (screened and fast decay),
seeds of unequal shell counts (zero padding), diagonal errors and a covariance that needs
regularising.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import cholesky

import kappamap.fit.core as core
import kappamap.fit.dilation as dilation
import kappamap.fit.search as search
from kappamap.fit import ProfileInput, fit_joint, profile_input
from kappamap.fit.covariance import Whitener, regularise_covariance
from kappamap.fit.dilation import DilationScatter
from kappamap.models import Z_SERIES

DATA = Path(__file__).parent / "data"
REL = 1e-9  # the fast path reorders floating-point sums and uses other (exact) identities
#: kappa, kappa2 and their intervals, as a fraction of the search range (see _tolerances)
KAPPA_REL_RANGE = 1e-8


# ---------------------------------------------------------------- the straightforward reference

def ref_screened_basis(r, kappa2, r_out):
    """Elementwise: series for |z| <= Z_SERIES, else sine/cosine or two exponentials."""
    r, k2 = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(kappa2, dtype=float))
    R = float(r_out)
    delta = R - r
    z = -k2 * delta**2
    ser = np.abs(z) <= Z_SERIES
    with np.errstate(all="ignore"):
        c0 = [1.0 / math.factorial(2 * k + 1) for k in range(14)]
        c1 = [2.0 * (k + 1) / math.factorial(2 * k + 3) for k in range(14)]
        f0, f1 = np.full(z.shape, c0[-1]), np.full(z.shape, c1[-1])
        for k in range(12, -1, -1):
            f0 = f0 * z + c0[k]
        for k in range(12, -1, -1):
            f1 = f1 * z + c1[k]
        q = np.sqrt(np.abs(k2)) * R
        scale = np.where(k2 < 0, np.exp(-q) * (1.0 + q + 0.5 * q * q), 1.0)
        series = scale * 3.0 / r**2 * (delta**3 * f1 + r * R * delta * f0)
        k = np.sqrt(np.abs(k2))
        phase = k * delta
        osc = 3.0 * ((1.0 + k * k * r * R) * np.sin(phase) - phase * np.cos(phase)) / (k**3 * r * r)
        a, b = k * r, k * R
        mod = 1.5 * (1.0 + b + 0.5 * b * b) * ((a + 1.0) * (b - 1.0) * np.exp(-a)
                                              - (a - 1.0) * (b + 1.0) * np.exp(a - 2.0 * b)) / (k**3 * r * r)
    return np.where(ser, series, np.where(k2 > 0, osc, mod))


def ref_make_whiteners(sems, covs, eigen_floor):
    out = []
    for sem, cov in zip(sems, covs):
        if cov is None:
            out.append((Whitener(sem=sem), "diagonal", ""))
            continue
        reg, note = regularise_covariance(cov, eigen_floor)
        chol = cholesky(reg, lower=True, check_finite=True)
        out.append((Whitener(sem=np.sqrt(np.diag(reg)), chol=chol), "full", note))
    return out


def _colour(w, v):
    return w.sem[:, None] * v if w.chol is None and v.ndim == 2 else (w.sem * v if w.chol is None else w.chol @ v)


def ref_dilation_scatter(blocks, r_out):
    c, v = [], []
    for b in blocks:
        design = np.column_stack([b.whiten(search.shell_basis(b.x, b.spread, 0.0, r_out)), b.whiten(b.x)])
        inv = np.linalg.inv(design.T @ design)
        beta = inv @ (design.T @ b.y)
        c.append(float(beta[1]))
        v.append(float(inv[1, 1]))
    c_arr, w = np.asarray(c), 1.0 / np.asarray(v)
    c_bar = float(np.sum(w * c_arr) / np.sum(w))
    q = float(np.sum(w * (c_arr - c_bar) ** 2))
    denom = float(np.sum(w) - np.sum(w * w) / np.sum(w))
    tau2 = max(0.0, (q - (len(c) - 1)) / denom) if denom > 0 else 0.0
    return DilationScatter(tau2, q, len(c), tuple(c), tuple(np.sqrt(v)))


def ref_d0_error(problem, k2, amps, r_in, scale2, vary_kappa):
    R = problem.r_out
    h = 1e-6 * max(1.0, abs(k2)) if k2 != 0 else 1e-8
    nb, shared = len(problem.blocks), problem.shared_amplitude
    n_amp = 1 if shared else nb
    at = problem.bases(np.array([k2, k2 + h, k2 - h]))
    cols = [np.concatenate([b[0] if (shared or i == j) else np.zeros(b.shape[1]) for i, b in enumerate(at)])
            for j in range(n_amp)]
    if vary_kappa:
        cols.append(np.concatenate([a * (b[1] - b[2]) / (2 * h) for a, b in zip(amps, at)]))
    J = np.column_stack(cols)
    b_in = float(ref_screened_basis(r_in, k2, R))
    g = [b_in / n_amp] * n_amp
    if vary_kappa:
        g.append(float(np.mean(amps)) * float((ref_screened_basis(r_in, k2 + h, R)
                                               - ref_screened_basis(r_in, k2 - h, R)) / (2 * h)))
    gv = np.asarray(g)
    v = float(gv @ (np.linalg.inv(J.T @ J) * scale2) @ gv)
    return math.sqrt(v) if v >= 0 else math.nan


@pytest.fixture
def reference(monkeypatch):
    """Swap the straightforward reference in for the package's fast path (inside the block)."""
    def use():
        for module in (search, core):
            monkeypatch.setattr(module, "screened_basis", ref_screened_basis)
        monkeypatch.setattr(core, "make_whiteners", ref_make_whiteners)
        monkeypatch.setattr(core, "dilation_scatter", ref_dilation_scatter)
        monkeypatch.setattr(core, "_d0_error", ref_d0_error)
    return use


# ---------------------------------------------------------------- the points

def _real_points():
    points = [[run["profile"] for run in json.loads((DATA / "seed_profiles_n4000.json").read_text())["runs"]]]
    for name in ("seed_profiles_dilation_n4000.json", "seed_profiles_wall_n2000.json"):
        points += [[run["profile"] for run in pt["runs"]] for pt in json.loads((DATA / name).read_text())["points"]]
    out = []
    for profiles in points:
        inputs = [profile_input(p)[0] for p in profiles]
        r_out, r_in = float(profiles[0]["r_out"]), float(profiles[0]["r_in"])
        for group in (inputs, inputs[:3], inputs[:1], inputs[1:]):
            out.append((group, r_out, r_in))
    return out


def _synthetic_points():
    """Screened and fast-decay points, unequal shell counts, diagonal errors, a covariance to regularise."""
    rng = np.random.default_rng(11)
    r_out, r_in = 12.0, 1.0
    r = np.arange(1.6, 11.0, 0.8)
    spread = np.full(r.size, 0.2)
    sem = 3e-4 * (r / r[0]) ** -1.0
    lag = np.abs(np.subtract.outer(np.arange(r.size), np.arange(r.size)))
    cov = 0.4 ** lag * np.outer(sem, sem)
    chol = np.linalg.cholesky(cov)
    points = []
    for kappa2 in (0.25, -0.2, 0.0):
        shape = search.shell_basis(r, spread, kappa2, r_out)
        seeds = []
        for i in range(6):
            d = 0.02 * (1 + 0.1 * i) * shape / shape[0] + chol @ rng.standard_normal(r.size)
            count = np.full(r.size, 300)
            if i == 2:
                count[-2:] = 3  # two shells fewer than the others: padded blocks
            seeds.append(ProfileInput(r=r, d_r=d, d_r_sem=sem, count=count, cov=cov, r_spread=spread))
        points.append((seeds, r_out, r_in))
        diagonal = [ProfileInput(r=p.r, d_r=p.d_r, d_r_sem=p.d_r_sem, count=p.count, r_spread=p.r_spread)
                    for p in seeds]
        points.append((diagonal, r_out, r_in))
    near_singular = 0.999 * np.ones((r.size, r.size)) + 0.001 * np.eye(r.size)
    odd = [ProfileInput(r=p.r, d_r=p.d_r, d_r_sem=p.d_r_sem, count=p.count, r_spread=p.r_spread,
                        cov=near_singular * np.outer(sem, sem) if i == 0 else cov)
           for i, p in enumerate(points[0][0])]
    points.append((odd, r_out, r_in))
    return points


OPTIONS = ({}, {"shared_amplitude": True}, {"delta_bic_anomalous": -1e9})


def _tolerances(ref: dict) -> dict[str, float]:
    """Absolute tolerances of the kappa family: ``REL`` of the search range of the fit.

    The minimum of a flat profile chi2 (kappa near 0 in a quasi-elastic point) moves with the
    rounding of chi2 by a fraction of its error bar, not of its value (a kappa of 0.02 may move
    by 1e-10); an error bar is a difference of nearby numbers (interval ends, leave-one-out
    refits) and carries their rounding.  Both are held to :data:`KAPPA_REL_RANGE` of the range
    searched (the largest difference measured on these cases is 2.7e-9 of it, a leave-one-seed-out
    refit with kappa = 0.003 per lj length; every other number agrees to 1.5e-9 relative or better).
    The evidence (``delta_bic``, ``likelihood_ratio``) is a difference of two chi2 values and is
    held to ``REL`` of the classical chi2.
    """
    k2_range = max(abs(ref["kappa2_search_min"]), abs(ref["kappa2_search_max"]))
    chi2 = abs(ref["chi2_classical"])
    out = ({"kappa": KAPPA_REL_RANGE * math.sqrt(k2_range), "kappa2": KAPPA_REL_RANGE * k2_range}
           if math.isfinite(k2_range) else {})
    if math.isfinite(chi2):
        out.update(delta_bic=REL * chi2, likelihood_ratio=REL * chi2)
    return out


def _assert_same(fast, ref, where, tol=None, key=""):
    """Every number equal to ``REL`` relative, the kappa family also to :func:`_tolerances`."""
    if isinstance(ref, dict):
        assert fast.keys() == ref.keys(), where
        tol = tol or _tolerances(ref)
        for k in ref:
            _assert_same(fast[k], ref[k], f"{where}.{k}", tol, k)
    elif isinstance(ref, (list, tuple)):
        assert len(fast) == len(ref), where
        for i, (a, b) in enumerate(zip(fast, ref)):
            _assert_same(a, b, f"{where}[{i}]", tol, key)
    elif isinstance(ref, float):
        family = "kappa2" if key.startswith("kappa2") else "kappa" if key.startswith("kappa") else key
        abs_tol = (tol or {}).get(family, 0.0)
        assert (math.isnan(fast) and math.isnan(ref)) or math.isclose(fast, ref, rel_tol=REL,
                                                                     abs_tol=max(abs_tol, 1e-300)), (where, fast, ref)
    else:
        assert fast == ref, (where, fast, ref)


@pytest.mark.parametrize("kind", ["real", "synthetic"])
def test_fast_joint_fit_gives_the_reference_numbers(reference, kind):
    points = _real_points() if kind == "real" else _synthetic_points()
    cases = [(p, o) for p in points for o in OPTIONS]
    fast = [fit_joint(seeds, r_out, r_in, **o).to_dict() for (seeds, r_out, r_in), o in cases]
    reference()
    ref = [fit_joint(seeds, r_out, r_in, **o).to_dict() for (seeds, r_out, r_in), o in cases]
    for i, (f, r) in enumerate(zip(fast, ref)):
        _assert_same(f, r, f"case {i}")
    # the cases reach what they are meant to: every class the rule can give, the refits, padding
    responses = {r["response"] for r in ref}
    assert {"quasi-elastic", "anomalous"} <= responses
    assert any(r["leave_one_seed_out"] for r in ref)
    if kind == "synthetic":
        assert "fast-decay" in responses or any(r["kappa2"] < 0 for r in ref)
        assert any(r["cov_regularisation"] for r in ref)
        assert any(r["covariance"] == "diagonal" for r in ref)
        assert any(r["n_shells"] % r["n_seeds_used"] for r in ref)  # seeds of unequal shell counts


def test_reference_basis_is_the_package_basis_on_both_branches_and_the_series():
    """The table path of the package basis against the elementwise reference (sine/cosine form)."""
    from kappamap.models import screened_basis

    r_out = 11.3
    r = np.concatenate([np.linspace(0.4, r_out - 0.01, 97), [r_out - 1e-6]])
    k2 = np.concatenate([-np.linspace(0.0, 3.0, 61)[1:] ** 2, [0.0], np.linspace(0.0, 3.0, 61)[1:] ** 2])
    table = screened_basis(r[None, :], k2[:, None], r_out)
    ref = ref_screened_basis(r[None, :], k2[:, None], r_out)
    row_max = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.isfinite(table)) and np.all(np.abs(table - ref) <= 1e-13 * row_max)


def test_seed_mean_is_numpys_nanmean_bit_for_bit():
    """The summary's seed means (kappamap.phasemap._seed_mean) against np.nanmean: missing values,
    NaN, infinities, magnitudes from 1e-5 to 1e5, 1 to 11 seeds."""
    from kappamap.phasemap import _seed_mean

    rng = np.random.default_rng(1)
    for n in range(1, 12):
        for _ in range(100):
            values = list(rng.normal(size=n) * 10 ** rng.uniform(-5, 5))
            if rng.random() < 0.3:
                values[rng.integers(n)] = math.nan
            if rng.random() < 0.05:
                values[rng.integers(n)] = math.inf
            members = [{"pack": {"p": v}} for v in values] + [{"pack": {}}]  # one seed without the value
            ref = float(np.nanmean(values)) if np.isfinite(values).any() else math.nan
            got = _seed_mean(members, ("pack", "p"))
            assert (math.isnan(ref) and math.isnan(got)) or got == ref, (values, got, ref)
