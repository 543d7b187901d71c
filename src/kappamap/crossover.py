"""The crossover pressure: where the fraction of anomalous runs crosses one half.

Along a curve of fixed damping ratio and inflation the runs are indexed by the
dimensionless pressure ``p = P / k_n`` of their packing.  Each run is a Bernoulli
trial, anomalous or not.  The probability of an anomalous run is modelled as a
logistic function of ``x = log10 p``::

    P(anomalous | x) = 1 / (1 + exp(-(a + b x)))

fitted by maximum likelihood (Newton / IRLS on the two parameters, with a
weak ridge ``ridge * b**2 / 2`` that keeps the fit finite when the classes are
perfectly separated).  The crossover is where the probability is one half:
``x* = -a / b``, so ``P*/k_n = 10**x*``.

Its interval comes from a stratified bootstrap over seeds: at every pressure
point the runs (one per seed) are drawn with replacement, the logistic fit is
repeated, and the central ``level`` quantiles of ``x*`` give the interval.  A
replica whose crossover falls outside the sampled range of ``x`` (or whose
slope has the wrong sign) is not a crossover inside the data; the fraction of
such replicas is reported, and the interval is then open on that side.

Everything is dimensionless; pressures are ``P / k_n`` (LAMMPS ``units lj``,
where the Hertz ``k_n`` has the units of a pressure).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CrossoverResult", "logistic_fit", "crossover_pressure"]

_NAN = math.nan


@dataclass(frozen=True)
class CrossoverResult:
    """Crossover pressure of one curve (all values dimensionless).

    Attributes
    ----------
    p_star : float
        ``P*/k_n`` where the fitted anomalous probability is one half (NaN when
        there is no crossover inside the sampled pressures).
    p_star_lo, p_star_hi : float
        Bootstrap interval of ``P*/k_n`` at ``level``; NaN on a side where more
        than ``(1 - level) / 2`` of the replicas have no crossover inside the
        data (the interval is open there).
    level : float
        Confidence level of the interval.
    slope : float
        ``b``, the change of the log-odds of "anomalous" per decade of pressure
        (negative: anomalous at low pressure).
    n_runs, n_points : int
        Runs and distinct pressure points used.
    n_boot : int
        Bootstrap replicas.
    outside_fraction : float
        Fraction of replicas without a crossover inside the sampled range.
    anomalous_fraction : float
        Fraction of all runs that are anomalous.
    reason : str
        Why ``p_star`` is NaN or the interval is open; empty otherwise.
    """

    p_star: float = _NAN
    p_star_lo: float = _NAN
    p_star_hi: float = _NAN
    level: float = 0.68
    slope: float = _NAN
    n_runs: int = 0
    n_points: int = 0
    n_boot: int = 0
    outside_fraction: float = _NAN
    anomalous_fraction: float = _NAN
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict."""
        return asdict(self)


def logistic_fit(x: ArrayLike, y: ArrayLike, ridge: float = 1e-3,
                 max_iter: int = 50) -> tuple[float, float]:
    """Maximum-likelihood logistic regression ``P(y = 1) = 1 / (1 + exp(-(a + b x)))``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Predictor (here ``log10 P/k_n``), centred internally for stability.
    y : array_like, shape (n,)
        Outcomes, 0 or 1.
    ridge : float
        Penalty ``ridge * b**2 / 2`` on the slope (not on the intercept), which
        keeps the fit finite for perfectly separated data.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    (a, b) : tuple of float
        Intercept and slope in the original ``x``.
    """
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    x0 = float(np.mean(x))
    xs = np.std(x)
    xs = float(xs) if xs > 0 else 1.0
    u = (x - x0) / xs
    design = np.column_stack([np.ones_like(u), u])
    beta = np.zeros(2)
    penalty = np.diag([0.0, ridge / (xs * xs)])  # ridge * b**2 / 2 with b = beta1 / xs
    for _ in range(max_iter):
        eta = design @ beta
        prob = 0.5 * (1.0 + np.tanh(0.5 * eta))  # overflow-free sigmoid
        weight = prob * (1.0 - prob)
        gradient = design.T @ (y - prob) - penalty @ beta
        hessian = design.T @ (design * weight[:, None]) + penalty + 1e-12 * np.eye(2)
        step = np.linalg.solve(hessian, gradient)
        beta = beta + step
        if np.max(np.abs(step)) < 1e-10:
            break
    b = beta[1] / xs
    a = beta[0] - b * x0
    return float(a), float(b)


def _crossing(x: NDArray, y: NDArray, ridge: float) -> tuple[float, float]:
    """(x*, slope) of one logistic fit; x* is NaN when the slope vanishes."""
    a, b = logistic_fit(x, y, ridge=ridge)
    return (-a / b if b != 0 else _NAN), b


def crossover_pressure(
    pressure: ArrayLike,
    anomalous: ArrayLike,
    point: ArrayLike | None = None,
    *,
    level: float = 0.68,
    n_boot: int = 1000,
    ridge: float = 1e-3,
    seed: int = 0,
) -> CrossoverResult:
    """Crossover pressure ``P*/k_n`` of one curve, with a bootstrap interval over seeds.

    Parameters
    ----------
    pressure : array_like, shape (n_runs,)
        Dimensionless pressure ``P/k_n`` of each run's packing (> 0; runs with
        NaN or non-positive values are left out).
    anomalous : array_like, shape (n_runs,)
        True where the run is classified anomalous.
    point : array_like, shape (n_runs,), optional
        Label of each run's parameter point (runs at one point differ by their
        seed); the bootstrap resamples within each point.  Default: runs with
        equal pressure form a point.
    level : float
        Confidence level of the interval, in (0, 1).
    n_boot : int
        Bootstrap replicas (0: no interval).
    ridge : float
        Slope penalty of :func:`logistic_fit`.
    seed : int
        Seed of the bootstrap's random generator (results are reproducible).

    Returns
    -------
    CrossoverResult
        Never raises for degenerate data: ``p_star`` is then NaN and ``reason``
        says why.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    p = np.asarray(pressure, dtype=float).ravel()
    y = np.asarray(anomalous, dtype=bool).ravel()
    labels = p if point is None else np.asarray(point).ravel()
    if not (p.shape == y.shape == labels.shape):
        raise ValueError(f"pressure, anomalous and point need equal lengths, got "
                         f"{p.shape}, {y.shape}, {labels.shape}")
    keep = np.isfinite(p) & (p > 0)
    p, y, labels = p[keep], y[keep], labels[keep]
    x = np.log10(p) if len(p) else p
    _, group = np.unique(labels, return_inverse=True)
    n_points = int(group.max() + 1) if len(group) else 0
    base = dict(level=level, n_runs=int(len(p)), n_points=n_points,
                anomalous_fraction=float(y.mean()) if len(y) else _NAN)
    if n_points < 2:
        return CrossoverResult(**base, reason=f"{n_points} pressure point(s): need at least 2")
    if y.all() or not y.any():
        which = "every" if y.all() else "no"
        return CrossoverResult(**base, reason=f"{which} run is anomalous: no crossover inside "
                                              f"P/k_n = {p.min():.3g} to {p.max():.3g}")
    x_lo, x_hi = float(x.min()), float(x.max())
    x_star, slope = _crossing(x, y.astype(float), ridge)
    inside = math.isfinite(x_star) and x_lo <= x_star <= x_hi
    result = dict(base, slope=slope, p_star=10.0**x_star if inside else _NAN)
    reasons = [] if inside else [f"the fitted crossover (log10 P/k_n = {x_star:.3g}) lies outside "
                                 f"the sampled range [{x_lo:.3g}, {x_hi:.3g}]"]
    if n_boot <= 0:
        return CrossoverResult(**result, reason="; ".join(reasons))
    rng = np.random.default_rng(seed)
    # stratified resampling: every replica draws each point's runs with replacement
    idx = np.concatenate([m[rng.integers(0, len(m), size=(n_boot, len(m)))]
                          for m in (np.flatnonzero(group == g) for g in range(n_points))], axis=1)
    stars = _censored_crossings(x[idx], y[idx], slope, x_lo, x_hi, ridge)
    outside = float(np.mean(~np.isfinite(stars)))
    ordered = stars[~np.isnan(stars)]
    tail = (1.0 - level) / 2.0
    lo = hi = _NAN
    if len(ordered):
        q_lo, q_hi = np.quantile(ordered, [tail, 1.0 - tail], method="inverted_cdf")
        lo = 10.0**q_lo if math.isfinite(q_lo) else _NAN
        hi = 10.0**q_hi if math.isfinite(q_hi) else _NAN
    if not (math.isfinite(lo) and math.isfinite(hi)):
        reasons.append(f"{outside:.0%} of the bootstrap replicas have no crossover inside the sampled "
                       f"range: the interval is open")
    return CrossoverResult(**result, p_star_lo=lo, p_star_hi=hi, n_boot=int(n_boot),
                           outside_fraction=outside, reason="; ".join(reasons))


def _logistic_fit_batch(x: NDArray, y: NDArray, ridge: float, max_iter: int = 50) -> tuple[NDArray, NDArray]:
    """:func:`logistic_fit` of every row of ``x``, ``y`` (shape (n_replicas, n)) at once.

    Newton iterations on all rows together; a row stops iterating once its own
    step is below 1e-10 (the rows are independent), so the cost follows the rows
    that still move.  Returns the intercepts and slopes, shape (n_replicas,).
    """
    x0 = x.mean(axis=1, keepdims=True)
    xs = x.std(axis=1, keepdims=True)
    xs = np.where(xs > 0, xs, 1.0)
    u_all = (x - x0) / xs
    penalty_all = ridge / (xs[:, 0] ** 2)
    beta = np.zeros((x.shape[0], 2))
    if x.shape[0] > 1:
        # start every row from row 0's optimum (in each row's own units): bootstrap replicas are alike,
        # so Newton needs a few steps instead of about a dozen; the optimum is unique (the ridge makes
        # the problem strictly convex), so the start does not change it
        a0, b0 = _logistic_fit_batch(x[:1], y[:1], ridge, max_iter)
        beta[:, 0], beta[:, 1] = a0[0] + b0[0] * x0[:, 0], b0[0] * xs[:, 0]
    active = np.arange(x.shape[0])
    u, yy, penalty = u_all, y, penalty_all  # the rows still iterating (copied only when some stop)
    for _ in range(max_iter):
        bet = beta[active]
        # the same arithmetic as prob = 0.5 (1 + tanh(0.5 (a + b u))) etc., in place: the
        # (replicas, runs) temporaries, not the flops, dominate the bootstrap's cost
        prob = bet[:, 1:] * u
        prob += bet[:, :1]
        prob *= 0.5
        np.tanh(prob, out=prob)
        prob += 1.0
        prob *= 0.5
        weight = 1.0 - prob
        weight *= prob
        resid = yy - prob
        g0 = resid.sum(axis=1)
        resid *= u
        g1 = resid.sum(axis=1) - penalty * bet[:, 1]
        h00 = weight.sum(axis=1) + 1e-12
        weight *= u  # weight u
        h01 = weight.sum(axis=1)
        weight *= u  # weight u^2
        h11 = weight.sum(axis=1) + penalty + 1e-12
        det = h00 * h11 - h01 * h01
        step = np.stack([(h11 * g0 - h01 * g1) / det, (h00 * g1 - h01 * g0) / det], axis=1)
        beta[active] = bet + step
        moving = np.max(np.abs(step), axis=1) >= 1e-10
        if not moving.any():
            break
        if not moving.all():
            active, u, yy, penalty = active[moving], u[moving], yy[moving], penalty[moving]
    b = beta[:, 1] / xs[:, 0]
    a = beta[:, 0] - b * x0[:, 0]
    return a, b


def _censored_crossings(x: NDArray, y: NDArray, slope: float, x_lo: float, x_hi: float,
                        ridge: float) -> NDArray:
    """log10 P*/k_n of every bootstrap replica (rows of ``x``, ``y``), censored to the sampled range.

    A crossover beyond the sampled pressures is +inf or -inf on the side where it
    lies (so it counts in the quantiles as lying beyond that end); a replica whose
    slope has the other sign than the full fit's has no crossover of that kind and
    gives NaN (left out of the quantiles, counted in ``outside_fraction``).
    """
    falling = slope < 0  # anomalous at low pressure
    all_one, all_zero = y.all(axis=1), ~y.any(axis=1)
    # replicas with one class only have no finite optimum (the intercept runs off) and are
    # replaced below; fitting only the others saves the iterations they would take
    both = ~(all_one | all_zero)
    a, b = np.zeros(len(y)), np.zeros(len(y))
    if both.any():
        a[both], b[both] = _logistic_fit_batch(x[both], y[both].astype(float), ridge)
    with np.errstate(divide="ignore", invalid="ignore"):
        star = np.where(b != 0, -a / b, np.nan)
    star = np.where(np.sign(b) != np.sign(slope), np.nan, star)
    star = np.where(star > x_hi, np.inf, np.where(star < x_lo, -np.inf, star))
    # one class only: the crossover lies beyond the end where the other class would start
    one_class = np.where(all_one == falling, np.inf, -np.inf)
    return np.where(all_one | all_zero, one_class, star)


CURVE_DIMS = ("n_atoms", "k_n", "drag_ratio", "inflation")
"""A crossover curve: every sweep coordinate but the packing fraction (which sets P/k_n) and the seed."""

CROSSOVER_ATTRS: dict[str, tuple[str, str]] = {
    "p_star": ("dimensionless", "crossover pressure P*/k_n: fitted anomalous fraction crosses one half"),
    "p_star_lo": ("dimensionless", "lower end of the bootstrap interval of P*/k_n (NaN: open)"),
    "p_star_hi": ("dimensionless", "upper end of the bootstrap interval of P*/k_n (NaN: open)"),
    "p_star_slope": ("dimensionless", "logistic slope: change of the log-odds of anomalous per decade of P/k_n"),
    "p_star_runs": ("dimensionless", "runs in the crossover fit"),
    "p_star_points": ("dimensionless", "pressure points (packing fractions) in the crossover fit"),
    "p_star_outside_fraction": ("dimensionless", "fraction of bootstrap replicas without a crossover inside the data"),
}


def crossover_table(pressure: ArrayLike, anomalous: ArrayLike, curve: list[tuple], point: list[tuple],
                    **options: Any) -> list[tuple[tuple, CrossoverResult]]:
    """:func:`crossover_pressure` of every curve.

    Parameters
    ----------
    pressure, anomalous : array_like, shape (n_runs,)
        ``P/k_n`` of each run's packing and whether the run is anomalous.
    curve : list of tuple, length n_runs
        The curve each run belongs to (e.g. its :data:`CURVE_DIMS` values).
    point : list of tuple, length n_runs
        The parameter point of each run within its curve (runs at a point differ by seed).
    **options
        Passed to :func:`crossover_pressure`.

    Returns
    -------
    list of (curve, CrossoverResult), sorted by curve.
    """
    p = np.asarray(pressure, dtype=float)
    y = np.asarray(anomalous, dtype=bool)
    rows_of: dict[tuple, list[int]] = {}
    for i, c in enumerate(curve):  # one pass, the runs of each curve in their input order
        rows_of.setdefault(c, []).append(i)
    out = []
    for key in sorted(rows_of):
        rows = rows_of[key]
        labels = np.array([hash(point[i]) for i in rows])
        out.append((key, crossover_pressure(p[rows], y[rows], labels, **options)))
    return out
