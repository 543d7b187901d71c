"""Fit the classical and the screened model to a shell-averaged profile.

Fit
---
Weighted least squares with weights ``1 / d_r_sem**2`` on the usable shells
(finite ``r, d_r, d_r_sem``, ``d_r_sem > 0``, ``count >= min_count``,
``r_min <= r <= r_max``, ``r < r_out``).  Both models are
``amplitude * basis(r)`` (see :mod:`kappamap.models`); the amplitude is solved
linearly, leaving the profile chi2 of the screened model as a function of the
single non-linear parameter, the signed ``kappa2``.  It has several local
minima once ``kappa r_out > pi``, so it is first evaluated on a grid uniform in
the signed ``kappa = sign(kappa2) sqrt|kappa2|`` with step
``grid_step / r_out`` (default 0.1 rad of phase across the system, some 30
points per local minimum), then refined with ``scipy.optimize.minimize_scalar``
between the neighbours of the best grid point.  ``kappa2 = 0`` (the classical
model) is on the grid, so ``chi2_screened <= chi2_classical``.  The default
search range is ``|kappa| <= pi / (2 h)`` with ``h`` the median shell spacing
(``DEFAULT_KAPPA_MAX_FACTOR = 0.5`` of the Nyquist limit ``pi / h``): a
wavelength shorter than four shells is not a resolved screening profile, and
searching up to Nyquist doubles the false "anomalous" rate on noise (below).

Error bars
----------
``kappa2_lo, kappa2_hi`` bound the region where the profile chi2 (amplitude
re-optimised) is below ``chi2_min + error_scale**2`` (the Delta chi2 = 1
interval, on the hull of all grid points inside it, so a second minimum that is
almost as good widens the interval instead of being ignored).  ``kappa =
sqrt|kappa2|`` maps it to ``[kappa_lo, kappa_hi]``; when the ``kappa2``
interval contains 0, ``kappa_lo = 0`` (the kink of ``sqrt|kappa2|``).
``kappa_err = max(kappa_hi - kappa, kappa - kappa_lo)`` and likewise
``kappa2_err``: the smallest symmetric error bar that contains the interval,
so ``|kappa_true - kappa| <= kappa_err`` whenever the interval covers the
true value.  If the interval reaches the search bound, ``kappa_interval_at_bound``
is True and the error is only a lower bound.

Error inflation (decision: inflate, never deflate)
--------------------------------------------------
``d_r_sem`` is the standard error of a shell mean computed as if particles
were independent; displacements in a packing are spatially correlated (more
so in plastic, anomalous runs), so the stated errors are lower bounds and
chi2 per degree of freedom of the screened (more general) fit above 1 means
they are too small.  We then scale all errors by
``error_scale = sqrt(chi2_screened / dof_screened)`` (PDG-style scale
factor), which widens the kappa interval (threshold ``Delta chi2 =
error_scale**2``), the d0 errors and shrinks the BIC differences (both BICs
use chi2 / error_scale**2).  A chi2 per dof below 1 is not used to shrink the
errors (with ~20 shells it fluctuates by +-30 % by chance alone).  The test
suite checks that with correctly stated errors coverage stays near 68 % and
that with errors understated by a factor of 2 the inflation restores it.
``inflate_errors=False`` switches this off.

Classification
--------------
``delta_bic = bic_classical - bic_screened`` with
``bic = chi2 / error_scale**2 + n_params ln(n_shells)`` (1 parameter
classical, 2 screened).  In order:

1. fewer than ``MIN_SHELLS`` usable shells, or no significant signal
   (``snr = sqrt((chi2_zero - chi2_best) / error_scale**2) < MIN_SIGNAL_SNR``):
   "undetermined";
2. ``delta_bic > DELTA_BIC_ANOMALOUS`` (= 6, "strong" evidence on the Kass &
   Raftery 1995 scale, 2 ln B > 6): "anomalous", unless the best kappa is at
   the search bound (then "undetermined": screening preferred but kappa not
   resolved);
3. ``delta_bic < DELTA_BIC_QUASI_ELASTIC`` (= 2, "not worth more than a bare
   mention") and the classical fit is acceptable, chi2 p-value with the
   stated errors ``>= P_ACCEPT_CLASSICAL`` (= 1e-3): "quasi-elastic";
4. otherwise "undetermined" (positive but not strong evidence, or neither
   model describes the data within the stated errors).

Measured false-"anomalous" rate on classical synthetic profiles (24 unit
shells, r_out = 25): 0/300 with correctly stated errors; about 3 % when the
stated errors are 3x too small (the scale factor is then estimated from the
data, and the multi-minimum kappa search has a look-elsewhere effect that the
BIC penalty of one parameter does not cover; it was 6 % with the search up to
Nyquist).

``reason`` says why a result is undetermined (empty otherwise).  Degenerate
input never raises; it gives "undetermined" with a reason.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize
from scipy.special import chdtrc

from kappamap.models import classical_basis, screened_basis

if TYPE_CHECKING:  # xarray is only needed by the caller of fit_dataset
    import xarray as xr

__all__ = [
    "FitResult",
    "fit_profile",
    "fit_dataset",
    "DELTA_BIC_ANOMALOUS",
    "DELTA_BIC_QUASI_ELASTIC",
    "P_ACCEPT_CLASSICAL",
    "MIN_SIGNAL_SNR",
    "MIN_SHELLS",
    "DEFAULT_MIN_COUNT",
    "DEFAULT_GRID_STEP",
    "DEFAULT_KAPPA_MAX_FACTOR",
    "RESPONSES",
]

#: delta_bic above which the response is "anomalous" (strong evidence, Kass & Raftery).
DELTA_BIC_ANOMALOUS = 6.0
#: delta_bic below which screening is "not worth more than a bare mention".
DELTA_BIC_QUASI_ELASTIC = 2.0
#: smallest chi2 p-value (stated errors) of an acceptable classical fit.
P_ACCEPT_CLASSICAL = 1e-3
#: smallest signal-to-noise ratio (in sigma) of the best model against d_r = 0.
MIN_SIGNAL_SNR = 3.0
#: fewest usable shells (screened parameters + 1).
MIN_SHELLS = 3
#: default smallest particle count of a usable shell.
DEFAULT_MIN_COUNT = 10
#: default search bound |kappa| <= factor * pi / (median shell spacing).
DEFAULT_KAPPA_MAX_FACTOR = 0.5
#: default grid step of the kappa search, in units of 1 / r_out (radians of phase).
DEFAULT_GRID_STEP = 0.1
RESPONSES = ("quasi-elastic", "anomalous", "undetermined")

_NAN = math.nan


@dataclass
class FitResult:
    """Result of :func:`fit_profile`; lengths in lj length.

    ``kappa2`` [lj length**-2] is signed (< 0: modified-Bessel branch);
    ``kappa = sqrt|kappa2|`` [lj length**-1]; amplitudes are dimensionless;
    ``d0`` values [lj length] are the model at the physical ``r_in``; chi2,
    BIC, p-values, ``snr``, ``error_scale`` are dimensionless.
    """

    response: str = "undetermined"
    reason: str = ""
    kappa2: float = _NAN
    kappa2_err: float = _NAN
    kappa2_lo: float = _NAN
    kappa2_hi: float = _NAN
    kappa: float = _NAN
    kappa_err: float = _NAN
    kappa_lo: float = _NAN
    kappa_hi: float = _NAN
    kappa_interval_at_bound: bool = False
    kappa_at_bound: bool = False
    branch: str = ""
    amplitude: float = _NAN
    amplitude_classical: float = _NAN
    d0: float = _NAN
    d0_err: float = _NAN
    d0_classical: float = _NAN
    d0_classical_err: float = _NAN
    chi2_zero: float = _NAN
    chi2_classical: float = _NAN
    chi2_screened: float = _NAN
    dof_classical: int = 0
    dof_screened: int = 0
    chi2_red_classical: float = _NAN
    chi2_red_screened: float = _NAN
    p_classical: float = _NAN
    p_screened: float = _NAN
    error_scale: float = _NAN
    snr: float = _NAN
    bic_classical: float = _NAN
    bic_screened: float = _NAN
    delta_bic: float = _NAN
    n_shells: int = 0
    r_min_fit: float = _NAN
    r_max_fit: float = _NAN
    r_in: float = _NAN
    r_out: float = _NAN
    kappa2_search_min: float = _NAN
    kappa2_search_max: float = _NAN
    min_count: int = DEFAULT_MIN_COUNT
    inflate_errors: bool = True
    r_used: list[float] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict (floats, ints, bools, str, list); NaN kept as float NaN."""
        out: dict[str, Any] = {}
        for k, v in asdict(self).items():
            if isinstance(v, (bool, np.bool_)):
                out[k] = bool(v)
            elif isinstance(v, (int, np.integer)):
                out[k] = int(v)
            elif isinstance(v, (float, np.floating)):
                out[k] = float(v)
            elif isinstance(v, list):
                out[k] = [float(x) for x in v]
            else:
                out[k] = v
        return out


def _chi2_of(b: NDArray, y: NDArray, w: NDArray) -> tuple[float, float]:
    """Best amplitude and chi2 of y ~ A b with weights w."""
    sbb = float(np.sum(w * b * b))
    if not sbb > 0 or not math.isfinite(sbb):
        return 0.0, float(np.sum(w * y * y))
    a = float(np.sum(w * b * y)) / sbb
    res = y - a * b
    return a, float(np.sum(w * res * res))


def fit_profile(
    r: ArrayLike,
    d_r: ArrayLike,
    d_r_sem: ArrayLike,
    count: ArrayLike | None,
    r_out: float,
    r_in: float,
    *,
    min_count: int = DEFAULT_MIN_COUNT,
    r_min: float | None = None,
    r_max: float | None = None,
    kappa2_bounds: tuple[float, float] | None = None,
    grid_step: float = DEFAULT_GRID_STEP,
    inflate_errors: bool = True,
    r_spread: ArrayLike | None = None,
) -> FitResult:
    """Fit the classical and the screened model and classify the response.

    Parameters
    ----------
    r : array_like, shape (n,)
        Shell radii (centres or mean particle radii) [lj length].
    d_r : array_like, shape (n,)
        Shell-mean radial displacement [lj length].
    d_r_sem : array_like, shape (n,)
        Its standard error [lj length]; shells with NaN or non-positive values
        are dropped.
    count : array_like, shape (n,), or None
        Particles per shell; shells with ``count < min_count`` are dropped
        (None: no count cut).
    r_out : float
        Wall radius [lj length], where both models vanish.
    r_in : float
        Physical radius of the inflated sphere [lj length]; ``d0`` is the model
        there.  NaN gives NaN ``d0``.
    min_count : int
        Smallest usable shell count.
    r_min, r_max : float, optional
        Fitted range [lj length]; defaults ``r_in`` (0 if NaN) and ``r_out``.
    kappa2_bounds : (float, float), optional
        Search range of the signed ``kappa2`` [lj length**-2]; default
        ``(-kmax**2, kmax**2)`` with ``kmax = DEFAULT_KAPPA_MAX_FACTOR * pi / h``,
        ``h`` the median spacing of the used shells.
    grid_step : float
        Grid step in signed ``kappa`` times ``r_out`` [dimensionless].
    inflate_errors : bool
        Scale errors by ``sqrt(chi2_red_screened)`` when it exceeds 1.
    r_spread : array_like, shape (n,), optional
        Standard deviation of the particle radii in each shell [lj length].
        If given, the model value of a shell is ``(m(r - s) + m(r + s)) / 2``,
        which has the shell's first two moments of ``r`` and so removes the
        bias ``m''(r) s**2 / 2`` of evaluating a curved profile at one point
        (about 11 % of ``d_r`` at r = 1.5 for unit shells; 0.5 % left over).
        Use with ``r`` = mean particle radius per shell.

    Returns
    -------
    FitResult
        Never raises for degenerate data: ``response = "undetermined"`` and
        ``reason`` then say what was wrong.
    """
    r = np.asarray(r, dtype=float).ravel()
    spread = (np.zeros(r.shape) if r_spread is None
              else np.nan_to_num(np.asarray(r_spread, dtype=float).ravel(), nan=0.0))
    y_all = np.asarray(d_r, dtype=float).ravel()
    sem = np.asarray(d_r_sem, dtype=float).ravel()
    cnt = (np.full(r.shape, np.inf) if count is None
           else np.asarray(count, dtype=float).ravel())
    if not (r.shape == y_all.shape == sem.shape == cnt.shape == spread.shape):
        raise ValueError(
            f"r, d_r, d_r_sem, count must have equal lengths, got "
            f"{r.shape}, {y_all.shape}, {sem.shape}, {cnt.shape}"
        )
    res = FitResult(r_in=float(r_in), r_out=float(r_out), min_count=int(min_count),
                    inflate_errors=bool(inflate_errors))
    if not (math.isfinite(r_out) and r_out > 0):
        res.reason = f"r_out = {r_out} is not a positive finite radius"
        return res
    if r_min is None:
        r_min = float(r_in) if math.isfinite(r_in) else 0.0
    if r_max is None:
        r_max = float(r_out)
    with np.errstate(invalid="ignore"):
        usable = (np.isfinite(r) & np.isfinite(y_all) & np.isfinite(sem) & (sem > 0)
                  & (cnt >= min_count) & (r > 0) & (r >= r_min) & (r <= r_max) & (r < r_out))
    n = int(np.count_nonzero(usable))
    res.n_shells = n
    if n < MIN_SHELLS:
        why = []
        if np.any(~np.isfinite(sem) | ~(sem > 0)):
            why.append(f"{int(np.count_nonzero(~(np.isfinite(sem) & (sem > 0))))} with NaN/zero sem")
        if np.any(~np.isfinite(y_all)):
            why.append(f"{int(np.count_nonzero(~np.isfinite(y_all)))} with NaN d_r")
        if np.any(cnt < min_count):
            why.append(f"{int(np.count_nonzero(cnt < min_count))} with count < {min_count}")
        res.reason = (f"only {n} usable shells in [{r_min:.4g}, {r_max:.4g}] (need >= {MIN_SHELLS})"
                      + (f"; of {len(r)} shells: " + ", ".join(why) if why else ""))
        return res
    order = np.argsort(r[usable])
    x = r[usable][order]
    y = y_all[usable][order]
    s = sem[usable][order]
    sp = np.clip(spread[usable][order], 0.0, 0.9 * x)
    two_point = bool(np.any(sp > 0))
    # two-point (sigma-point) shell quadrature; x itself when there is no spread
    x2 = np.concatenate([x - sp, x + sp]) if two_point else x
    w = 1.0 / s**2
    res.r_used = [float(v) for v in x]
    res.r_min_fit, res.r_max_fit = float(x[0]), float(x[-1])
    R = float(r_out)
    chi2_zero = float(np.sum(w * y * y))
    res.chi2_zero = chi2_zero

    def shell_basis(bvals: NDArray) -> NDArray:
        return 0.5 * (bvals[..., :n] + bvals[..., n:]) if two_point else bvals

    # classical
    bc = shell_basis(classical_basis(x2, R))
    a_c, chi2_c = _chi2_of(bc, y, w)
    res.amplitude_classical, res.chi2_classical = a_c, chi2_c
    res.dof_classical = n - 1
    res.chi2_red_classical = chi2_c / (n - 1)
    res.p_classical = float(chdtrc(n - 1, chi2_c))

    # screened: grid over signed kappa, s = sign(kappa2) sqrt|kappa2|
    if kappa2_bounds is None:
        h = float(np.median(np.diff(x)))
        kmax = DEFAULT_KAPPA_MAX_FACTOR * math.pi / (h if h > 0 else 1.0)
        lo2, hi2 = -kmax**2, kmax**2
    else:
        lo2, hi2 = (float(v) for v in kappa2_bounds)
        if not lo2 <= hi2:
            raise ValueError(f"kappa2_bounds must be (lo, hi) with lo <= hi, got {kappa2_bounds}")
    res.kappa2_search_min, res.kappa2_search_max = lo2, hi2
    s_lo = -math.sqrt(-lo2) if lo2 < 0 else math.sqrt(lo2)
    s_hi = math.sqrt(hi2) if hi2 > 0 else -math.sqrt(-hi2)
    ds = grid_step / R
    n_grid = max(3, int(math.ceil((s_hi - s_lo) / ds)) + 1)
    grid = np.linspace(s_lo, s_hi, n_grid)
    if s_lo < 0 < s_hi:
        grid = np.union1d(grid, [0.0])

    def k2_of(sv: float | NDArray) -> float | NDArray:
        return sv * np.abs(sv)

    def chi2_at(sv: float) -> float:
        return _chi2_of(shell_basis(screened_basis(x2, k2_of(sv), R)), y, w)[1]

    with np.errstate(all="ignore"):
        B = shell_basis(screened_basis(x2[None, :], k2_of(grid)[:, None], R))
        sbb = (B * B) @ w
        sby = B @ (w * y)
        chi2_grid = chi2_zero - np.where(sbb > 0, sby**2 / np.where(sbb > 0, sbb, 1.0), 0.0)
    chi2_grid = np.where(np.isfinite(chi2_grid), chi2_grid, np.inf)
    i = int(np.argmin(chi2_grid))
    s_best, chi2_best = float(grid[i]), float(chi2_at(float(grid[i])))
    a_lo, a_hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    if a_hi > a_lo:
        opt = optimize.minimize_scalar(chi2_at, bounds=(a_lo, a_hi), method="bounded",
                                       options={"xatol": ds * 1e-7})
        if opt.fun < chi2_best:
            s_best, chi2_best = float(opt.x), float(opt.fun)
    chi2_s = min(chi2_best, chi2_c)  # k2 = 0 is in the family
    if chi2_c <= chi2_best and s_lo <= 0 <= s_hi:
        s_best = 0.0
    k2 = float(k2_of(s_best))
    b_s = shell_basis(screened_basis(x2, k2, R))
    a_s, _ = _chi2_of(b_s, y, w)
    res.kappa2, res.kappa, res.amplitude = k2, abs(s_best), a_s
    res.branch = "oscillatory (j1, y1)" if k2 > 0 else ("modified (i1, k1)" if k2 < 0
                                                        else "classical (kappa2 = 0)")
    res.chi2_screened = chi2_s
    res.dof_screened = n - 2
    res.chi2_red_screened = chi2_s / (n - 2)
    res.p_screened = float(chdtrc(n - 2, chi2_s))
    res.kappa_at_bound = bool(s_best <= grid[0] + 1e-3 * ds or s_best >= grid[-1] - 1e-3 * ds)

    scale2 = max(1.0, res.chi2_red_screened) if inflate_errors else 1.0
    res.error_scale = math.sqrt(scale2)

    # Delta chi2 = scale2 interval (hull of all grid points inside it)
    thr = chi2_s + scale2
    inside = np.nonzero(chi2_grid <= thr)[0]
    left_in = min(s_best, float(grid[inside[0]])) if len(inside) else s_best
    right_in = max(s_best, float(grid[inside[-1]])) if len(inside) else s_best
    at_bound = False

    def crossing(s_out: float, s_in: float) -> float:
        f = lambda sv: chi2_at(sv) - thr  # noqa: E731
        try:
            return float(optimize.brentq(f, s_out, s_in, xtol=ds * 1e-6))
        except (ValueError, RuntimeError):
            return s_in

    below = grid[grid < left_in]
    if len(below):
        s_l = crossing(float(below[-1]), left_in)
    else:
        s_l, at_bound = left_in, True
    above = grid[grid > right_in]
    if len(above):
        s_r = crossing(float(above[0]), right_in)
    else:
        s_r, at_bound = right_in, True
    res.kappa_interval_at_bound = at_bound
    res.kappa2_lo, res.kappa2_hi = float(k2_of(s_l)), float(k2_of(s_r))
    res.kappa2_err = max(res.kappa2_hi - k2, k2 - res.kappa2_lo)
    if s_l <= 0 <= s_r:
        res.kappa_lo, res.kappa_hi = 0.0, max(abs(s_l), abs(s_r))
    else:
        res.kappa_lo, res.kappa_hi = min(abs(s_l), abs(s_r)), max(abs(s_l), abs(s_r))
    res.kappa_err = max(res.kappa_hi - res.kappa, res.kappa - res.kappa_lo)

    # d0 and its error (linearised, amplitude and kappa2 jointly)
    if math.isfinite(r_in) and r_in > 0:
        bc_in = float(classical_basis(r_in, R))
        res.d0_classical = a_c * bc_in
        sbb_c = float(np.sum(w * bc * bc))
        res.d0_classical_err = (abs(bc_in) * math.sqrt(max(1.0, res.chi2_red_classical)
                                                       if inflate_errors else 1.0)
                                / math.sqrt(sbb_c) if sbb_c > 0 else _NAN)
        b_in = float(screened_basis(r_in, k2, R))
        res.d0 = a_s * b_in
        res.d0_err = _d0_error(x2, w, R, r_in, a_s, k2, scale2)
    # goodness, evidence
    n_log = math.log(n)
    res.bic_classical = chi2_c / scale2 + 1 * n_log
    res.bic_screened = chi2_s / scale2 + 2 * n_log
    res.delta_bic = res.bic_classical - res.bic_screened
    res.snr = math.sqrt(max(chi2_zero - chi2_s, 0.0) / scale2)
    _classify(res)
    return res


def _d0_error(x2: NDArray, w: NDArray, R: float, r_in: float, a: float, k2: float,
              scale2: float) -> float:
    """Linearised error of d0 = a b(r_in; k2) with a and k2 fitted jointly.

    ``x2`` holds the two quadrature radii of every shell (length 2n) or the
    shell radii themselves (length n).
    """
    n = len(w)
    h = 1e-6 * max(1.0, abs(k2)) if k2 != 0 else 1e-8

    def sb(kk: float) -> NDArray:
        v = screened_basis(x2, kk, R)
        return 0.5 * (v[:n] + v[n:]) if len(x2) == 2 * n else v

    b = sb(k2)
    db = (sb(k2 + h) - sb(k2 - h)) / (2 * h)
    J = np.column_stack([b, a * db])
    F = J.T @ (w[:, None] * J)
    b_in = float(screened_basis(r_in, k2, R))
    db_in = float((screened_basis(r_in, k2 + h, R) - screened_basis(r_in, k2 - h, R)) / (2 * h))
    g = np.array([b_in, a * db_in])
    try:
        cov = np.linalg.inv(F) * scale2
    except np.linalg.LinAlgError:
        return _NAN
    v = float(g @ cov @ g)
    return math.sqrt(v) if v >= 0 and math.isfinite(v) else _NAN


def _classify(res: FitResult) -> None:
    if not res.snr >= MIN_SIGNAL_SNR:
        res.response = "undetermined"
        res.reason = (f"no significant displacement signal: snr = {res.snr:.3g} sigma "
                      f"< {MIN_SIGNAL_SNR:g}")
    elif res.delta_bic > DELTA_BIC_ANOMALOUS:
        if res.kappa_at_bound:
            res.response = "undetermined"
            res.reason = (f"delta_bic = {res.delta_bic:.3g} favours screening but the best "
                          f"kappa2 = {res.kappa2:.4g} is at the search bound")
        else:
            res.response, res.reason = "anomalous", ""
    elif res.delta_bic < DELTA_BIC_QUASI_ELASTIC:
        if res.p_classical >= P_ACCEPT_CLASSICAL:
            res.response, res.reason = "quasi-elastic", ""
        else:
            res.response = "undetermined"
            res.reason = (f"classical fit poor (chi2/dof = {res.chi2_red_classical:.3g}, "
                          f"p = {res.p_classical:.2g} < {P_ACCEPT_CLASSICAL:g}) and screening "
                          f"not better (delta_bic = {res.delta_bic:.3g}); errors may be "
                          f"underestimated")
    else:
        res.response = "undetermined"
        res.reason = (f"{DELTA_BIC_QUASI_ELASTIC:g} <= delta_bic = {res.delta_bic:.3g} <= "
                      f"{DELTA_BIC_ANOMALOUS:g}: evidence for screening positive but not strong")


def fit_dataset(ds: xr.Dataset, *, radius: str = "r_mean", **options: Any) -> FitResult:
    """Fit a profile dataset from :func:`kappamap.profile.profile_dataset`.

    Parameters
    ----------
    ds : xarray.Dataset
        With variables ``d_r``, ``d_r_sem``, ``count`` on coordinate ``r`` and
        attributes ``r_out``, ``r_in``.
    radius : str
        Abscissa: ``"r_mean"`` (default: mean particle radius per shell, with
        ``r_std`` as ``r_spread`` so the model is averaged over the shell's
        radial spread; falls back to the shell centre where it is NaN or
        absent) or ``"r"`` (shell centres, point evaluation).
    **options
        Passed to :func:`fit_profile` (``min_count``, ``r_min``, ``r_max``,
        ``kappa2_bounds``, ``grid_step``, ``inflate_errors``).

    Returns
    -------
    FitResult
    """
    rc = ds["r"].to_numpy().astype(float)
    if radius == "r_mean" and "r_mean" in ds:
        rm = ds["r_mean"].to_numpy().astype(float)
        rr = np.where(np.isfinite(rm), rm, rc)
    elif radius in ("r", "r_mean"):
        rr = rc
    else:
        raise ValueError(f"radius must be 'r_mean' or 'r', got {radius!r}")
    count = ds["count"].to_numpy() if "count" in ds else None
    if radius == "r_mean" and "r_mean" in ds and "r_std" in ds and "r_spread" not in options:
        options["r_spread"] = np.where(np.isfinite(ds["r_mean"].to_numpy()),
                                       ds["r_std"].to_numpy(), 0.0)
    return fit_profile(
        rr, ds["d_r"].to_numpy(), ds["d_r_sem"].to_numpy(), count,
        float(ds.attrs["r_out"]), float(ds.attrs.get("r_in", math.nan)), **options,
    )
