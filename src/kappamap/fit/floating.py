"""Floating-radii fit mode: r_out (and an effective r_in) fitted, as arXiv 2209.05311 did.

The paper fits its profiles with ``r_in`` and ``r_out`` as free parameters.
Of the two, only ``r_out`` changes the *shape* of the model: both models are
``d(r) = A b(r; kappa2, r_out)`` with ``b(r_out) = 0``, and the paper's
``(d0, r_in)`` enter only through ``A = d0 / b(r_in)`` (see
:mod:`kappamap.models`).  With ``d0`` free, ``r_in`` is therefore not
identifiable.  The floating mode makes it identifiable the one physical way:
``d0`` is the imposed displacement of the inflated sphere's surface,
``d_imposed = r_in - r_in_before`` [lj length], and ``r_in`` is the radius
where the fitted field reaches it.  ``(r_in, kappa2, r_out)`` at fixed
``d_imposed`` is a re-parametrisation of ``(A, kappa2, r_out)``, so the
fitted ``r_in`` costs no parameter of its own; ``r_out`` costs one, in both
models.

Parameters and ranges
---------------------
* ``r_out`` is fitted in ``[R_OUT_FLOAT_RANGE[0], R_OUT_FLOAT_RANGE[1]] x``
  the wall radius (default 0.9 to 1.1; the paper's figure values lie within
  2 % of the wall radii of its packing fractions).  The shells used are the
  same as in the physical mode (selected with the wall radius), so the two
  modes fit the same data.
* ``r_in`` (:func:`effective_r_in`) is the largest radius in
  ``[R_IN_FLOAT_MIN, r_out_fit / 2]`` where ``A b(r) = d_imposed``; NaN, with
  a note, where the fitted field does not reach ``d_imposed`` there.
* Classical: ``K + 1`` parameters (K amplitudes, ``r_out``); screened:
  ``K + 2``.  ``delta_bic`` compares the two with these counts, so the
  classical model gets the same freedom in ``r_out`` as the screened one.
* The "anomalous" threshold is :data:`DELTA_BIC_ANOMALOUS_FLOATING` = 12
  unless the caller gives a rule or ``delta_bic_anomalous``: on real-noise
  nulls the floating mode at 8 calls 2.8 +- 1.0 % of classical truths
  anomalous, at 12 1.4 +- 0.7 % (at most the physical rule's 1.6 +- 0.4 % at 8).

Method
------
``r_out`` is profiled out on a grid of :data:`R_OUT_GRID_POINTS` values
across its range, with a parabola through the best three grid values (the
chi2 is smooth in ``r_out``); the kappa search, its refinement and the
profile-likelihood interval of :mod:`.search` then run on this profiled chi2,
so the kappa interval includes the uncertainty of ``r_out``.  The reported
values come from a direct evaluation at the best ``(kappa2, r_out)``.  The
``d0`` errors are conditional on the fitted ``r_out``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq, minimize, minimize_scalar
from scipy.special import chdtrc

from kappamap.fit.result import FitResult
from kappamap.fit.search import (
    Block,
    Problem,
    Search,
    _grid,
    _zoom_minimum,
    kappa_interval,
    signed_kappa2,
)
from kappamap.models import screened_basis

__all__ = ["RADII_MODES", "R_OUT_FLOAT_RANGE", "R_OUT_GRID_POINTS", "R_IN_FLOAT_MIN",
           "DELTA_BIC_ANOMALOUS_FLOATING",
           "FloatingProfile", "fit_floating", "effective_r_in", "imposed_displacement"]

#: the fit modes of the radii: the physical r_in and wall r_out, or both fitted.
RADII_MODES = ("physical", "floating")
#: range of the fitted r_out, as factors of the wall radius [dimensionless].
R_OUT_FLOAT_RANGE = (0.9, 1.1)
#: grid points of the fitted r_out across its range.
R_OUT_GRID_POINTS = 41
#: profiled chi2 evaluations up to this many kappa2 values refine r_out exactly (else: grid parabola).
EXACT_PROFILE_MAX = 32
#: delta_bic threshold of "anomalous" in the floating mode, unless a rule is given.  Calibrated
#: on 288 real-noise classical surrogates of the runs the physical rule was calibrated on
#: (validation/results/calibration_floating.json): 12 gives 1.4 +- 0.7 % false "anomalous",
#: at most the physical rule's rate at its threshold 8 (1.6 +- 0.4 %); 8 would give 2.8 +- 1.0 % here.
DELTA_BIC_ANOMALOUS_FLOATING = 12.0
#: smallest fitted r_in [lj length].
R_IN_FLOAT_MIN = 0.05

_NAN = math.nan


def imposed_displacement(r_in: float, r_in_before: float) -> float:
    """Imposed radial displacement of the inflated sphere's surface, ``r_in - r_in_before`` [lj length].

    NaN if either radius is not finite.
    """
    if not (math.isfinite(r_in) and math.isfinite(r_in_before)):
        return _NAN
    return float(r_in - r_in_before)


def effective_r_in(amplitude: float, kappa2: float, r_out: float, d_imposed: float,
                   r_lo: float = R_IN_FLOAT_MIN, r_hi: float | None = None) -> float:
    """Largest ``r`` in ``[r_lo, r_hi]`` where ``amplitude * b(r; kappa2, r_out) = d_imposed``.

    Parameters
    ----------
    amplitude : float
        Fitted amplitude (dimensionless).
    kappa2 : float
        Signed kappa2 [lj length**-2].
    r_out : float
        Model wall radius [lj length].
    d_imposed : float
        Displacement to reach [lj length], > 0.
    r_lo, r_hi : float
        Search range [lj length]; ``r_hi`` defaults to ``r_out / 2``.

    Returns
    -------
    float
        The radius [lj length]; NaN if there is none in the range.
    """
    r_hi = 0.5 * r_out if r_hi is None else r_hi
    if not (math.isfinite(amplitude) and math.isfinite(d_imposed) and d_imposed > 0 and r_hi > r_lo):
        return _NAN
    r = np.linspace(r_lo, r_hi, 2001)
    f = amplitude * screened_basis(r, kappa2, r_out) - d_imposed
    sign_change = np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) <= 0)[0]
    if not len(sign_change):
        return _NAN
    i = int(sign_change[-1])
    if f[i] == 0.0:
        return float(r[i])
    if f[i + 1] == 0.0:
        return float(r[i + 1])

    def g(x: float) -> float:
        return float(amplitude * screened_basis(x, kappa2, r_out)) - d_imposed

    return float(brentq(g, float(r[i]), float(r[i + 1]), xtol=1e-10))


@dataclass
class FloatingProfile:
    """The chi2 of blocks profiled over ``r_out`` on a grid (duck-types :class:`~.search.Problem` for the search).

    ``r_out_grid`` [lj length] shape (g,); ``problems`` one :class:`Problem` per grid value.
    """

    blocks: list[Block]
    r_out_grid: NDArray[np.float64]
    shared_amplitude: bool = False

    def __post_init__(self) -> None:
        self.problems = [Problem(blocks=self.blocks, r_out=float(R), shared_amplitude=self.shared_amplitude)
                         for R in self.r_out_grid]

    def profile(self, kappa2: NDArray[np.float64] | float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                                     NDArray[np.bool_]]:
        """Chi2 minimised over ``r_out``, the minimising ``r_out`` and whether it is at the range's end.

        Parameters
        ----------
        kappa2 : ndarray, shape (m,)
            Signed kappa2 [lj length**-2].

        Returns
        -------
        (ndarray, ndarray, ndarray), each of shape (m,)
        """
        k2 = np.atleast_1d(np.asarray(kappa2, dtype=float))
        table = np.vstack([p.fit(k2)[0] for p in self.problems])  # (g, m)
        g = len(self.r_out_grid)
        i = np.argmin(table, axis=0)
        cols = np.arange(table.shape[1])
        best = table[i, cols]
        r_best = self.r_out_grid[i].astype(float)
        inner = (i > 0) & (i < g - 1)
        if inner.any():
            ii, cc = i[inner], cols[inner]
            y0, y1, y2 = table[ii - 1, cc], table[ii, cc], table[ii + 1, cc]
            h = self.r_out_grid[1] - self.r_out_grid[0]
            curv = y0 - 2 * y1 + y2
            with np.errstate(all="ignore"):
                shift = np.where(curv > 0, 0.5 * (y0 - y2) / curv, 0.0)
                value = np.where(curv > 0, y1 - 0.125 * (y0 - y2) ** 2 / curv, y1)
            ok = np.isfinite(value) & (np.abs(shift) <= 1.0)
            best[np.nonzero(inner)[0][ok]] = np.minimum(value[ok], y1[ok])
            r_best[np.nonzero(inner)[0][ok]] = self.r_out_grid[ii[ok]] + shift[ok] * h
        return best, r_best, ~inner

    def fit(self, kappa2: NDArray[np.float64] | float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Profiled chi2 and the minimising ``r_out`` (in place of the amplitudes of :meth:`Problem.fit`).

        For up to :data:`EXACT_PROFILE_MAX` values of ``kappa2`` (the refinements
        and interval ends) the minimum over ``r_out`` is refined by a bounded
        scalar minimisation of the direct chi2 between the grid neighbours of
        the best grid value; for more (the global grid) the parabola of
        :meth:`profile` is used.
        """
        k2 = np.atleast_1d(np.asarray(kappa2, dtype=float))
        best, r_best, _ = self.profile(k2)
        if len(k2) > EXACT_PROFILE_MAX:
            return best, r_best
        for j, kk in enumerate(k2):
            R, c, _ = self.best_r_out(float(kk), r_start=float(r_best[j]))
            best[j], r_best[j] = c, R
        return best, r_best

    def chi2_at(self, kappa2: float) -> float:
        return float(self.fit(np.array([kappa2]))[0][0])

    def best_r_out(self, kappa2: float, r_start: float | None = None) -> tuple[float, float, bool]:
        """The ``r_out`` minimising the directly evaluated chi2 at ``kappa2``, that chi2, and at-bound.

        ``r_start`` is the grid estimate when the caller has it (default: from :meth:`profile`).
        """
        lo, hi = float(self.r_out_grid[0]), float(self.r_out_grid[-1])
        h = float(self.r_out_grid[1] - self.r_out_grid[0])
        if r_start is None:
            r_start = float(self.profile(np.array([kappa2]))[1][0])
        a, b = max(lo, r_start - h), min(hi, r_start + h)

        def chi2(R: float) -> float:
            return Problem(blocks=self.blocks, r_out=R, shared_amplitude=self.shared_amplitude).chi2_at(kappa2)

        opt = minimize_scalar(chi2, bounds=(a, b), method="bounded", options={"xatol": 1e-4 * h})
        R, c = float(opt.x), float(opt.fun)
        nearest = float(self.r_out_grid[int(np.argmin(np.abs(self.r_out_grid - r_start)))])
        c_grid = chi2(nearest)  # the bounded search never evaluates its ends
        if c_grid < c:
            R, c = nearest, c_grid
        at_bound = abs(R - lo) < 1e-3 * h or abs(R - hi) < 1e-3 * h
        return R, c, at_bound


def _search(profile: FloatingProfile, bounds: tuple[float, float], grid_step: float,
            r_out_wall: float) -> Search:
    """The kappa search of :func:`kappamap.fit.search.search_kappa` on the profiled chi2."""
    lo2, hi2 = bounds
    s_lo = -math.sqrt(-lo2) if lo2 < 0 else math.sqrt(lo2)
    s_hi = math.sqrt(hi2) if hi2 > 0 else -math.sqrt(-hi2)
    ds = grid_step / r_out_wall
    n_grid = max(3, int(math.ceil((s_hi - s_lo) / ds)) + 1)
    grid = _grid(s_lo, s_hi, n_grid)
    chi2_grid = profile.fit(signed_kappa2(grid))[0]
    chi2_c = profile.chi2_at(0.0)
    i = int(np.argmin(chi2_grid))
    s_best, chi2_best = float(grid[i]), float(chi2_grid[i])
    a_lo, a_hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    if a_hi > a_lo:
        s_opt, chi2_opt = _zoom_minimum(profile, float(a_lo), float(a_hi))  # type: ignore[arg-type]
        if chi2_opt < chi2_best:
            s_best, chi2_best = s_opt, chi2_opt
    if chi2_c <= chi2_best and s_lo <= 0 <= s_hi:
        s_best, chi2_best = 0.0, chi2_c
    at_bound = bool(s_best <= grid[0] + 1e-3 * ds or s_best >= grid[-1] - 1e-3 * ds)
    return Search(grid=grid, chi2_grid=chi2_grid, s_best=s_best, chi2_best=min(chi2_best, chi2_c),
                  chi2_classical=chi2_c, step=ds, at_bound=at_bound)


def fit_floating(res: FitResult, blocks: list[Block], used: list[int], bounds: tuple[float, float],
                 grid_step: float, shared_amplitude: bool, d_imposed: float | None,
                 r_out_range: tuple[float, float] = R_OUT_FLOAT_RANGE) -> tuple[Problem, Problem, float]:
    """Both fits with ``r_out`` free; fills ``res`` up to the evidence (in place).

    Called by :func:`kappamap.fit.fit_joint` with ``radii="floating"`` after the
    shells are selected; ``res.r_out`` is the wall radius [lj length].

    Parameters
    ----------
    res : FitResult
        With ``r_in``, ``r_out`` (wall), ``n_seeds`` and ``inflate_errors`` set.
    blocks, used
        The whitened usable blocks and their seed indices.
    bounds : (float, float)
        Search range of the signed kappa2 [lj length**-2].
    grid_step : float
        Grid step of the kappa search, in signed kappa times the wall radius.
    shared_amplitude : bool
        Amplitude model.
    d_imposed : float or None
        Imposed displacement of the inflated sphere's surface [lj length] (for ``r_in_fit``).
    r_out_range : (float, float)
        Range of the fitted r_out in units of the wall radius.

    Returns
    -------
    (Problem, Problem, float)
        The screened and the classical problem at their fitted ``r_out``, and
        the error scale squared.
    """
    from kappamap.fit.core import _per_seed  # local: core imports this module

    R_wall = float(res.r_out)
    f_lo, f_hi = float(r_out_range[0]), float(r_out_range[1])
    if not 0 < f_lo < f_hi:
        raise ValueError(f"r_out_range must be (lo, hi) with 0 < lo < hi, got {r_out_range}")
    grid = np.linspace(f_lo * R_wall, f_hi * R_wall, R_OUT_GRID_POINTS)
    profile = FloatingProfile(blocks=blocks, r_out_grid=grid, shared_amplitude=shared_amplitude)
    search = _search(profile, bounds, grid_step, R_wall)
    k2 = float(signed_kappa2(search.s_best))
    R_s, chi2_s, s_edge = profile.best_r_out(k2)
    if k2 != 0.0:
        k2, R_s, chi2_s = _polish(blocks, shared_amplitude, float(search.s_best), R_s, chi2_s, search.step,
                                  float(grid[1] - grid[0]), (float(grid[0]), float(grid[-1])),
                                  (float(search.grid[0]), float(search.grid[-1])))
        search.s_best = float(np.sign(k2) * math.sqrt(abs(k2)))
    R_c, chi2_c, c_edge = profile.best_r_out(0.0)
    chi2_s, chi2_c = max(chi2_s, 0.0), max(chi2_c, 0.0)  # rounding of chi2_zero - explained
    if chi2_c <= chi2_s:  # the classical model is in the screened family
        k2, R_s, chi2_s, s_edge = 0.0, R_c, chi2_c, c_edge
        search.s_best = 0.0
    search.chi2_best = min(search.chi2_best, chi2_s)
    problem_s = Problem(blocks=blocks, r_out=R_s, shared_amplitude=shared_amplitude)
    problem_c = Problem(blocks=blocks, r_out=R_c, shared_amplitude=shared_amplitude)

    n, k = problem_s.n_data, problem_s.n_amplitudes
    res.radii = "floating"
    res.n_params_classical, res.n_params_screened = k + 1, k + 2
    res.dof_classical, res.dof_screened = n - k - 1, n - k - 2
    res.chi2_zero = problem_s.chi2_zero()
    _, amps_c = problem_c.fit(np.array([0.0]))
    _, amps = problem_s.fit(np.array([k2]))
    res.chi2_classical, res.chi2_screened = chi2_c, chi2_s
    res.amplitudes_classical = _per_seed(amps_c[0], used, res.n_seeds)
    res.amplitude_classical = float(np.mean(amps_c[0]))
    res.amplitudes = _per_seed(amps[0], used, res.n_seeds)
    res.amplitude = float(np.mean(amps[0]))
    res.kappa2, res.kappa = k2, abs(float(search.s_best))
    res.branch = ("oscillatory (j1, y1)" if k2 > 0 else "modified (i1, k1)" if k2 < 0
                  else "classical (kappa2 = 0)")
    res.kappa_at_bound = search.at_bound
    res.r_out_fit, res.r_out_fit_classical = R_s, R_c
    res.r_out_fit_at_bound = bool(s_edge or c_edge)
    res.r_out_fit_min, res.r_out_fit_max = float(grid[0]), float(grid[-1])
    res.chi2_red_classical = chi2_c / res.dof_classical if res.dof_classical > 0 else _NAN
    res.chi2_red_screened = chi2_s / res.dof_screened if res.dof_screened > 0 else _NAN
    res.p_screened = float(chdtrc(res.dof_screened, chi2_s)) if res.dof_screened > 0 else _NAN
    res.p_classical_stated = float(chdtrc(res.dof_classical, chi2_c)) if res.dof_classical > 0 else _NAN
    red = res.chi2_red_screened
    scale2 = max(1.0, red) if res.inflate_errors and math.isfinite(red) else 1.0
    res.error_scale = math.sqrt(scale2)
    res.p_classical = (float(chdtrc(res.dof_classical, chi2_c / scale2)) if res.dof_classical > 0 else _NAN)

    s_lo, s_hi, at_bound = kappa_interval(profile, search, scale2)  # type: ignore[arg-type]
    res.set_kappa_interval(float(s_lo), float(s_hi), at_bound)
    _r_out_interval(res, profile, k2, chi2_s + scale2)

    d_imp = _NAN if d_imposed is None else float(d_imposed)
    res.d_imposed = d_imp
    r_hi = 0.5 * R_s
    res.r_in_fit = effective_r_in(res.amplitude, k2, R_s, d_imp, R_IN_FLOAT_MIN, r_hi)
    res.r_in_fit_classical = effective_r_in(res.amplitude_classical, 0.0, R_c, d_imp, R_IN_FLOAT_MIN,
                                            0.5 * R_c)
    if math.isfinite(d_imp) and not math.isfinite(res.r_in_fit):
        res.notes = "; ".join(filter(None, [res.notes, (
            f"r_in_fit: the fitted field does not reach d_imposed = {d_imp:.4g} lj length in "
            f"[{R_IN_FLOAT_MIN:g}, {r_hi:.4g}] lj length")]))
    return problem_s, problem_c, scale2


def _polish(blocks: list[Block], shared_amplitude: bool, s0: float, R0: float, chi2_0: float, ds: float,
            dR: float, r_range: tuple[float, float], s_range: tuple[float, float]) -> tuple[float, float, float]:
    """Joint refinement of (signed kappa, r_out) by Nelder-Mead on the direct chi2, inside the ranges.

    Returns ``(kappa2, r_out, chi2)``; the start point when nothing better is found.
    """
    def chi2(v: NDArray[np.float64]) -> float:
        s, R = float(v[0]), float(v[1])
        if not (s_range[0] <= s <= s_range[1] and r_range[0] <= R <= r_range[1]):
            return math.inf
        return Problem(blocks=blocks, r_out=R, shared_amplitude=shared_amplitude).chi2_at(
            float(signed_kappa2(s)))

    x0 = np.array([s0, R0])
    simplex = np.array([x0, x0 + [ds, 0.0], x0 + [0.0, dR]])
    opt = minimize(chi2, x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-6 * ds, "fatol": 1e-9, "maxiter": 400})
    if opt.fun < chi2_0:
        return float(signed_kappa2(float(opt.x[0]))), float(opt.x[1]), float(opt.fun)
    return float(signed_kappa2(s0)), R0, chi2_0


def _r_out_interval(res: FitResult, profile: FloatingProfile, k2: float, threshold: float) -> None:
    """Grid-resolution hull of the r_out values whose chi2, minimised over kappa2, is below ``threshold``.

    Evaluated at the best kappa2 and on the search grid of kappa2 around it
    (the neighbours within the kappa interval); the resolution is the r_out
    grid step, so this is an indication, not a refined interval.
    """
    k2s = np.unique(np.concatenate([[k2], signed_kappa2(np.linspace(
        -math.sqrt(abs(res.kappa2_lo)) if res.kappa2_lo < 0 else math.sqrt(res.kappa2_lo),
        math.sqrt(res.kappa2_hi) if res.kappa2_hi > 0 else -math.sqrt(abs(res.kappa2_hi)), 15))]))
    table = np.vstack([p.fit(k2s)[0] for p in profile.problems]).min(axis=1)
    inside = profile.r_out_grid[table <= threshold]
    if len(inside):
        res.r_out_fit_lo = float(min(inside.min(), res.r_out_fit))
        res.r_out_fit_hi = float(max(inside.max(), res.r_out_fit))
    else:
        res.r_out_fit_lo = res.r_out_fit_hi = res.r_out_fit
