"""Size scaling of the joint seed fits: kappa(N), the evidence against N and kappa_inf.

The input is the seed-ensemble summary (``phase_map_summary.nc``,
:func:`kappamap.phasemap.build_summary`), read by its coordinates.  A *curve* is
one (k_n, phi, drag_ratio, inflation) with the packing size ``n_atoms`` varying
(``curves="fixed-phi"``), or one (k_n, drag_ratio, inflation) whose phi changes
with N so that the distance from jamming stays fixed (``curves="fixed-pressure"``:
at every size exactly one phi has a joint fit; the phi and the measured P/k_n of
each size are kept).

The finite-size form is ``kappa(r_out) = kappa_inf + c / r_out``:

- ``r_out`` (the wall radius) is the only length that changes with N, so ``1/r_out``
  is the leading term of a finite-size expansion;
- it nests both readings of the anomaly: screening with a length of its own
  (``c = 0``, kappa independent of N) and an anomaly set by the system size
  (``kappa_inf = 0``: kappa r_out constant, kappa drifts to 0).

It is fitted by weighted least squares to the *signed* kappa
``s = sign(kappa2) sqrt|kappa2|`` [1/lj length] of the joint fit (negative on the
fast-decay branch), weighted by the half-width of its profile-likelihood interval.
Those intervals cover the truth in only about half of the nulls at nominal 68 %
(docs/analysis.md), so the parameter errors are scaled by ``sqrt(chi2/dof)`` when
that exceeds 1, and the interval uses Student's t with ``dof`` degrees of freedom.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from scipy import stats

from . import __version__
from .phasemap import label_coordinates

SIZE_DIM = "n_atoms"
"""The summary dimension that is the size."""
CURVE_DIMS = ("k_n", "phi", "drag_ratio", "inflation")
"""Coordinates that are fixed along one size curve."""
REQUIRED = ("kappa2", "kappa2_lo", "kappa2_hi", "delta_bic", "response", "r_out", "pressure_over_k_n", "n_seeds")
"""Summary variables the size scaling reads."""
MIN_SIZES = 3
"""Fewest sizes with a finite kappa for the kappa_inf fit and the evidence trend."""
CURVES = ("fixed-phi", "fixed-pressure")
"""What is held fixed along a size curve besides k_n, drag_ratio and inflation."""


def curve_dims(curves: str) -> tuple[str, ...]:
    """The coordinates fixed along one size curve: :data:`CURVE_DIMS`, or without phi."""
    if curves not in CURVES:
        raise ValueError(f"curves must be one of {CURVES}, got {curves!r}")
    return CURVE_DIMS if curves == "fixed-phi" else tuple(d for d in CURVE_DIMS if d != "phi")


def phis_per_size_conflict(runs: Any) -> str:
    """Why a sweep cannot make fixed-pressure curves, or '' if it can.

    Parameters
    ----------
    runs : pandas.DataFrame
        The sweep's run table (:func:`kappamap.sweep.run_table`), one row per run, with
        the columns ``n_atoms`` and :data:`CURVE_DIMS` (k_n in lj pressure, inflation in
        percent; phi and drag_ratio dimensionless).

    Returns
    -------
    str
        '' when every fixed-pressure curve (one k_n, drag_ratio, inflation) has exactly one
        phi at each size; else a sentence naming the first curve and size with several.
    """
    keys = [SIZE_DIM, *curve_dims("fixed-pressure")]
    groups = runs.groupby(keys, sort=True)["phi"]
    counts = groups.nunique()
    several = counts[counts > 1]
    if several.empty:
        return ""
    first = several.index[0]
    phis = sorted(groups.get_group(first).unique())
    where = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, first))
    return (f"a fixed-pressure curve needs one phi per size, but {where} has phi = "
            f"{', '.join(f'{p:g}' for p in phis)}; {len(several)} (size, curve) pair(s) of the sweep have several")


def _one_phi_per_size(summary: xr.Dataset) -> xr.Dataset:
    """The summary on the fixed-pressure curves: at each size and curve the one phi with a joint fit.

    Raises ValueError naming the curve and size where several phis have a fit.
    """
    fitted = np.isfinite(summary["delta_bic"])
    several = fitted.sum("phi") > 1
    if bool(several.any()):
        where = several.where(several, drop=True).stack(point=[SIZE_DIM, "k_n", "drag_ratio", "inflation"])
        first = dict(zip([SIZE_DIM, "k_n", "drag_ratio", "inflation"], where["point"].values[0]))
        phis = summary["phi"].values[fitted.sel(first).values]
        raise ValueError(f"fixed-pressure curves need one phi per size, but {first} has joint fits at "
                         f"phi = {', '.join(f'{p:g}' for p in phis)}")
    kept = summary[list(REQUIRED)].where(fitted)
    out = kept.max("phi", skipna=True)
    out["phi_of_size"] = xr.where(fitted, summary["phi"], np.nan).max("phi", skipna=True)
    return out


def signed_kappa(kappa2: ArrayLike) -> np.ndarray:
    """``sign(kappa2) sqrt|kappa2|`` [1/lj length] of ``kappa2`` [1/lj length^2] (any shape)."""
    k2 = np.asarray(kappa2, dtype=float)
    return np.sign(k2) * np.sqrt(np.abs(k2))


@dataclass
class LineFit:
    """Weighted straight line ``y = intercept + slope x`` with its intervals.

    ``intercept_lo``/``_hi`` and ``slope_lo``/``_hi`` bound the interval at
    ``level`` (Student's t, ``dof`` degrees of freedom; normal when ``dof = 0``);
    ``*_err`` are the standard errors after scaling by ``error_scale`` =
    max(1, sqrt(chi2/dof)).  ``reason`` says why the fit is NaN (empty otherwise).
    """

    intercept: float = math.nan
    intercept_err: float = math.nan
    intercept_lo: float = math.nan
    intercept_hi: float = math.nan
    slope: float = math.nan
    slope_err: float = math.nan
    slope_lo: float = math.nan
    slope_hi: float = math.nan
    chi2: float = math.nan
    dof: int = 0
    error_scale: float = math.nan
    n_points: int = 0
    level: float = 0.68
    reason: str = ""

    def at_level(self, level: float) -> LineFit:
        """The same fit with its intervals at another confidence ``level`` (NaN stays NaN)."""
        q = _quantile(level, self.dof)
        return replace(self, level=level,
                       intercept_lo=self.intercept - q * self.intercept_err,
                       intercept_hi=self.intercept + q * self.intercept_err,
                       slope_lo=self.slope - q * self.slope_err, slope_hi=self.slope + q * self.slope_err)


def _quantile(level: float, dof: int) -> float:
    """Two-sided quantile of an interval at ``level``: Student's t with ``dof``, normal when ``dof = 0``."""
    return float(stats.t.ppf(0.5 + level / 2, dof)) if dof > 0 else float(stats.norm.ppf(0.5 + level / 2))


def fit_line(x: ArrayLike, y: ArrayLike, sigma: ArrayLike | None = None, level: float = 0.68,
             min_points: int = MIN_SIZES) -> LineFit:
    """Weighted least-squares line through the finite points.

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Abscissa and ordinate (any units; the slope has units of y / x).
    sigma : array_like, shape (n,), optional
        Standard errors of ``y`` (> 0). None: unweighted, the error scale then comes
        from the residuals alone (``chi2`` is the residual sum of squares).
    level : float
        Confidence level of the intervals, in (0, 1).
    min_points : int
        Fewest finite points (at least 2) for a fit; fewer give NaN and a ``reason``.

    Returns
    -------
    LineFit
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    weighted = sigma is not None
    s = np.asarray(sigma, dtype=float) if weighted else np.ones_like(y)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(s) & (s > 0)
    out = LineFit(level=level, n_points=int(ok.sum()))
    if out.n_points < max(2, min_points):
        out.reason = f"{out.n_points} usable points, fewer than {max(2, min_points)}"
        return out
    if np.ptp(x[ok]) == 0:
        out.reason = "all points at the same abscissa"
        return out
    w = 1.0 / s[ok] ** 2
    design = np.column_stack([np.ones(out.n_points), x[ok]])
    normal = design.T @ (w[:, None] * design)
    cov = np.linalg.inv(normal)
    beta = cov @ (design.T @ (w * y[ok]))
    resid = y[ok] - design @ beta
    out.chi2 = float(np.sum(w * resid**2))
    out.dof = out.n_points - 2
    if out.dof > 0:
        red = out.chi2 / out.dof
        scale2 = max(1.0, red) if weighted else red
    else:
        scale2 = 1.0
    out.error_scale = math.sqrt(scale2)
    err = np.sqrt(np.diag(cov) * scale2)
    out.intercept, out.slope = float(beta[0]), float(beta[1])
    out.intercept_err, out.slope_err = float(err[0]), float(err[1])
    return out.at_level(level)


def fit_kappa_inf(r_out: ArrayLike, kappa: ArrayLike, kappa_lo: ArrayLike, kappa_hi: ArrayLike,
                  level: float = 0.68) -> LineFit:
    """Fit ``kappa = kappa_inf + c / r_out`` (the module's finite-size form).

    Parameters
    ----------
    r_out : array_like, shape (n,)
        Wall radius of each size [lj length].
    kappa, kappa_lo, kappa_hi : array_like, shape (n,)
        Signed kappa and its interval [1/lj length]; the weight is
        ``2 / (kappa_hi - kappa_lo)``.
    level : float
        Confidence level of the kappa_inf interval.

    Returns
    -------
    LineFit
        ``intercept`` is kappa_inf [1/lj length], ``slope`` is c (dimensionless).
    """
    r_out = np.asarray(r_out, dtype=float)
    sigma = (np.asarray(kappa_hi, dtype=float) - np.asarray(kappa_lo, dtype=float)) / 2
    with np.errstate(divide="ignore"):
        return fit_line(1.0 / r_out, kappa, sigma, level=level)


_PER_SIZE = {
    "kappa": ("1 / lj length", "signed kappa sign(kappa2) sqrt|kappa2| of the joint fit of all seeds"),
    "kappa_lo": ("1 / lj length", "lower end of the joint fit's 68 % interval of the signed kappa"),
    "kappa_hi": ("1 / lj length", "upper end of the joint fit's 68 % interval of the signed kappa"),
    "kappa_r_out": ("dimensionless", "signed kappa times the wall radius"),
    "kappa_r_out_lo": ("dimensionless", "kappa_lo times the wall radius"),
    "kappa_r_out_hi": ("dimensionless", "kappa_hi times the wall radius"),
    "delta_bic": ("dimensionless", "BIC(classical) - BIC(screened) of the joint fit"),
    "r_out": ("lj length", "wall radius (seed mean)"),
    "pressure_over_k_n": ("dimensionless", "seed mean of the wall pressure over k_n before inflation"),
    "n_seeds": ("dimensionless", "seeds of the point"),
    "phi": ("dimensionless", "packing fraction at this size (fixed-pressure curves only)"),
}
_PER_CURVE = {
    "kappa_inf": ("1 / lj length", "kappa extrapolated to 1/r_out = 0 (fit kappa = kappa_inf + c / r_out)"),
    "kappa_inf_err": ("1 / lj length", "standard error of kappa_inf (scaled by max(1, sqrt(chi2/dof)))"),
    "kappa_inf_lo": ("1 / lj length", "lower end of the kappa_inf interval (Student t)"),
    "kappa_inf_hi": ("1 / lj length", "upper end of the kappa_inf interval (Student t)"),
    "finite_size_c": ("dimensionless", "c of kappa = kappa_inf + c / r_out"),
    "finite_size_c_err": ("dimensionless", "standard error of c"),
    "kappa_fit_chi2": ("dimensionless", "chi2 of the kappa_inf fit with the stated interval half-widths"),
    "kappa_fit_dof": ("dimensionless", "degrees of freedom of the kappa_inf fit"),
    "kappa_fit_error_scale": ("dimensionless", "max(1, sqrt(chi2/dof)) applied to the kappa_inf errors"),
    "kappa_fit_sizes": ("dimensionless", "sizes used by the kappa_inf fit"),
    "delta_bic_slope": ("dimensionless", "slope of delta_bic against ln N (unweighted least squares)"),
    "delta_bic_slope_err": ("dimensionless", "standard error of delta_bic_slope from the residuals"),
    "delta_bic_slope_lo": ("dimensionless", "lower end of the delta_bic_slope interval (Student t)"),
    "delta_bic_slope_hi": ("dimensionless", "upper end of the delta_bic_slope interval (Student t)"),
    "n_sizes": ("dimensionless", "sizes with a joint fit on the curve"),
    "kappa_inf_lo_95": ("1 / lj length", "lower end of the 95 % kappa_inf interval (Student t)"),
    "kappa_inf_hi_95": ("1 / lj length", "upper end of the 95 % kappa_inf interval (Student t)"),
    "delta_bic_slope_lo_95": ("dimensionless", "lower end of the 95 % delta_bic_slope interval (Student t)"),
    "delta_bic_slope_hi_95": ("dimensionless", "upper end of the 95 % delta_bic_slope interval (Student t)"),
}

#: the level of the second interval every curve gets beside ``level`` (a referee's usual one)
WIDE_LEVEL = 0.95


def _check(summary: xr.Dataset) -> None:
    missing = [name for name in REQUIRED if name not in summary]
    dims = [d for d in (SIZE_DIM, *CURVE_DIMS) if d not in summary.dims]
    if dims:
        raise ValueError(f"summary lacks the dimensions {dims}; it needs {[SIZE_DIM, *CURVE_DIMS]}")
    if missing:
        raise ValueError(f"summary lacks the variables {missing} (a summary made before kappa2_lo and "
                         f"kappa2_hi were stored must be rebuilt from its runs)")


def size_scaling(summary: xr.Dataset, level: float = 0.68, min_sizes: int = MIN_SIZES,
                 curves: str = "fixed-phi") -> xr.Dataset:
    """kappa(N), delta_bic(N) and kappa_inf of every size curve of a seed-ensemble summary.

    Parameters
    ----------
    summary : xarray.Dataset
        :func:`kappamap.phasemap.build_summary` output, with dimensions
        ``n_atoms`` and :data:`CURVE_DIMS` and the variables :data:`REQUIRED`.
    level : float
        Confidence level of the kappa_inf and delta_bic-slope intervals.
    min_sizes : int
        Fewest sizes with a finite joint fit for the curve's fits (at least 3).
    curves : {"fixed-phi", "fixed-pressure"}
        What a curve holds fixed (see the module docstring).  With
        ``"fixed-pressure"`` the result has no ``phi`` dimension and a per-size
        ``phi`` variable instead.

    Returns
    -------
    xarray.Dataset
        Per size (dims ``n_atoms`` and the curve dims; only curves with a joint fit at
        some size): ``kappa``, ``kappa_lo``, ``kappa_hi`` (signed), ``kappa_r_out`` and
        its interval, ``delta_bic``, ``response``, ``r_out``, ``pressure_over_k_n``,
        ``n_seeds``.  Per curve: ``kappa_inf`` with ``kappa_inf_err``, ``kappa_inf_lo``,
        ``kappa_inf_hi``, ``finite_size_c``, the fit's chi2, dof and error scale,
        ``delta_bic_slope`` (per unit ln N) with its interval, ``n_sizes`` and
        ``fit_reason``; and the 95 % intervals of both fits (:data:`WIDE_LEVEL`:
        ``kappa_inf_lo_95``, ``kappa_inf_hi_95``, ``delta_bic_slope_lo_95``,
        ``delta_bic_slope_hi_95``), whatever ``level`` is.  Units in each variable's
        ``units`` attribute, the level of each interval in its ``confidence_level``.

    Raises
    ------
    ValueError
        If a needed dimension or variable is missing, ``min_sizes < 3``, an
        unknown ``curves``, or (fixed-pressure) several phis at one size of a curve.
    """
    _check(summary)
    if min_sizes < 3:
        raise ValueError(f"min_sizes = {min_sizes}: a two-parameter fit needs at least 3 sizes to test anything")
    dims = curve_dims(curves)
    source = summary if curves == "fixed-phi" else _one_phi_per_size(summary)
    has_fit = np.isfinite(source["delta_bic"]).any(SIZE_DIM)
    stacked = has_fit.stack(curve=list(dims))
    keep = stacked["curve"].values[stacked.values]
    if len(keep) == 0:
        raise ValueError("summary has no point with a joint fit")
    sel = source.stack(curve=list(dims)).sel(curve=keep).transpose("curve", SIZE_DIM, ...)
    s = signed_kappa(sel["kappa2"].values)
    s_lo, s_hi = signed_kappa(sel["kappa2_lo"].values), signed_kappa(sel["kappa2_hi"].values)
    r_out = sel["r_out"].values.astype(float)
    n_atoms = sel[SIZE_DIM].values.astype(float)
    per_size = {
        "kappa": s, "kappa_lo": s_lo, "kappa_hi": s_hi,
        "kappa_r_out": s * r_out, "kappa_r_out_lo": s_lo * r_out, "kappa_r_out_hi": s_hi * r_out,
        "delta_bic": sel["delta_bic"].values.astype(float), "r_out": r_out,
        "pressure_over_k_n": sel["pressure_over_k_n"].values.astype(float),
        "n_seeds": sel["n_seeds"].values.astype(float),
        "response": sel["response"].values.astype(float),
    }
    if curves == "fixed-pressure":
        per_size["phi"] = sel["phi_of_size"].values.astype(float)
    per_curve: dict[str, list[Any]] = {name: [] for name in (*_PER_CURVE, "fit_reason")}
    for i in range(len(keep)):
        kfit = fit_kappa_inf(r_out[i], s[i], s_lo[i], s_hi[i], level=level)
        ok = np.isfinite(s[i])
        bfit = fit_line(np.log(n_atoms[ok]), per_size["delta_bic"][i][ok], None, level=level, min_points=min_sizes)
        reasons = [f"kappa_inf: {kfit.reason}" if kfit.reason else "",
                   f"delta_bic slope: {bfit.reason}" if bfit.reason else ""]
        if kfit.n_points < min_sizes and not kfit.reason:
            reasons[0] = f"kappa_inf: {kfit.n_points} sizes, fewer than {min_sizes}"
            kfit = LineFit(level=level, n_points=kfit.n_points)
        kwide, bwide = kfit.at_level(WIDE_LEVEL), bfit.at_level(WIDE_LEVEL)
        values = {
            "kappa_inf": kfit.intercept, "kappa_inf_err": kfit.intercept_err,
            "kappa_inf_lo": kfit.intercept_lo, "kappa_inf_hi": kfit.intercept_hi,
            "finite_size_c": kfit.slope, "finite_size_c_err": kfit.slope_err,
            "kappa_fit_chi2": kfit.chi2, "kappa_fit_dof": kfit.dof,
            "kappa_fit_error_scale": kfit.error_scale, "kappa_fit_sizes": kfit.n_points,
            "delta_bic_slope": bfit.slope, "delta_bic_slope_err": bfit.slope_err,
            "delta_bic_slope_lo": bfit.slope_lo, "delta_bic_slope_hi": bfit.slope_hi,
            "n_sizes": int(ok.sum()), "fit_reason": "; ".join(filter(None, reasons)),
            "kappa_inf_lo_95": kwide.intercept_lo, "kappa_inf_hi_95": kwide.intercept_hi,
            "delta_bic_slope_lo_95": bwide.slope_lo, "delta_bic_slope_hi_95": bwide.slope_hi,
        }
        for name, value in values.items():
            per_curve[name].append(value)
    curve_index = sel.indexes["curve"]
    ds = xr.Dataset(
        {name: (("curve", SIZE_DIM), values) for name, values in per_size.items()}
        | {name: ("curve", np.asarray(values)) for name, values in per_curve.items()},
    ).assign_coords(xr.Coordinates.from_pandas_multiindex(curve_index, "curve")).assign_coords(
        {SIZE_DIM: sel[SIZE_DIM].values})
    ds = ds.unstack("curve")
    for name, (units, long_name) in {**_PER_SIZE, **_PER_CURVE}.items():  # response: the summary's attrs
        if name in ds:
            ds[name].attrs.update(units=units, long_name=long_name)
    for name in ("kappa_inf_lo", "kappa_inf_hi", "delta_bic_slope_lo", "delta_bic_slope_hi"):
        ds[name].attrs["confidence_level"] = level
        ds[f"{name}_95"].attrs["confidence_level"] = WIDE_LEVEL
    ds["response"].attrs = dict(summary["response"].attrs)
    ds["response"] = ds["response"].fillna(-1).astype(np.int8)
    ds["response"].encoding["_FillValue"] = np.int8(-1)
    ds["fit_reason"] = ds["fit_reason"].fillna("").astype(str)
    ds["fit_reason"].attrs["long_name"] = "why a curve's fit is NaN (empty: both fits made)"
    for name in (SIZE_DIM, *dims):
        if name in summary.coords:
            ds[name].attrs.update(summary[name].attrs)
    label_coordinates(ds)  # also for a summary written before its coordinates carried units
    ds.attrs.update(
        title="kappamap size scaling: kappa and delta_bic of the joint seed fits against N, and kappa_inf",
        kappamap_version=__version__, units_system="LAMMPS units lj", conventions="CF-1.8",
        finite_size_form="kappa(r_out) = kappa_inf + c / r_out, weighted by the kappa interval half-widths",
        evidence_trend="delta_bic = a + b ln N, unweighted least squares",
        min_sizes=min_sizes, curves=curves,
    )
    return ds


def curve_label(coords: dict[str, Any]) -> str:
    """``k_n = 2000, phi = 0.647, +30 %``, or ``k_n = 2000, fixed P/k_n, +30 %`` without phi
    (units: k_n lj pressure, inflation percent)."""
    fixed = f"phi = {coords['phi']:g}" if "phi" in coords else "fixed P/k_n"
    return f"k_n = {coords['k_n']:g}, {fixed}, +{coords['inflation']:g} %"


def fitted_curves(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Coordinates of the curves of a :func:`size_scaling` result that have a joint fit at some size."""
    dims = [d for d in CURVE_DIMS if d in ds["n_sizes"].dims]
    stacked = ds["n_sizes"].stack(curve=dims)
    return [dict(zip(dims, key)) for key, n in zip(stacked["curve"].values, stacked.values)
            if np.isfinite(n) and n > 0]


def line_fit_dict(fit: LineFit) -> dict[str, Any]:
    """:class:`LineFit` as a plain dict."""
    return asdict(fit)


def plot_size_scaling(ds: xr.Dataset, path_stem: str, threshold: float = 8.0,
                      formats: Sequence[str] = ("png", "pdf")) -> list[str]:
    """Figure of a :func:`size_scaling` result: kappa against 1/r_out with the kappa_inf fit,
    kappa r_out against N, delta_bic against N (with the decision threshold).

    Returns the paths written (``path_stem`` + each format).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    for j, coords in enumerate(fitted_curves(ds)):
        point = ds.sel(coords)
        colour = f"C{j % 10}"
        inv = 1.0 / point["r_out"].values
        s, lo, hi = point["kappa"].values, point["kappa_lo"].values, point["kappa_hi"].values
        label = curve_label(coords)
        axes[0].errorbar(inv, s, yerr=[s - lo, hi - s], fmt="o", color=colour, capsize=3, label=label)
        if np.isfinite(point["kappa_inf"]):
            x = np.linspace(0, np.nanmax(inv) * 1.05, 50)
            axes[0].plot(x, float(point["kappa_inf"]) + float(point["finite_size_c"]) * x, "-", color=colour,
                         lw=1)
            axes[0].errorbar([0], [float(point["kappa_inf"])],
                             yerr=[[float(point["kappa_inf"] - point["kappa_inf_lo"])],
                                   [float(point["kappa_inf_hi"] - point["kappa_inf"])]],
                             fmt="s", color=colour, capsize=4, mfc="white")
        n = point[SIZE_DIM].values
        axes[1].errorbar(n, point["kappa_r_out"].values,
                         yerr=[point["kappa_r_out"].values - point["kappa_r_out_lo"].values,
                               point["kappa_r_out_hi"].values - point["kappa_r_out"].values],
                         fmt="o-", color=colour, capsize=3, label=label)
        axes[2].plot(n, point["delta_bic"].values, "o-", color=colour, label=label)
    axes[0].axhline(0, color="0.5", lw=0.8)
    axes[0].set(xlabel="1 / r_out [1 / lj length]", ylabel="signed kappa [1 / lj length]",
                title="kappa = kappa_inf + c / r_out (squares: kappa_inf)")
    axes[0].set_xlim(left=-0.002)
    axes[1].axhline(0, color="0.5", lw=0.8)
    axes[1].set(xscale="log", xlabel="N (spheres)", ylabel="signed kappa r_out (dimensionless)",
                title="kappa r_out: grows with N if screening has its own length")
    axes[2].axhline(threshold, color="k", ls="--", lw=0.8, label=f"anomalous above {threshold:g}")
    axes[2].set(xscale="log", xlabel="N (spheres)", ylabel="delta_bic of the joint fit (dimensionless)",
                title="evidence for screening against N")
    # the sizes themselves as the ticks: log-axis minor labels (3 x 10^3, 4 x 10^3, ...) overlap
    sizes = [int(v) for v in ds[SIZE_DIM].values]
    for ax in axes[1:]:
        ax.set_xticks(sizes, [f"{v:d}" for v in sizes], rotation=30)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axes[2].legend(fontsize=7)
    axes[0].legend(fontsize=7)
    paths = []
    for fmt in formats:
        path = f"{path_stem}.{fmt}"
        fig.savefig(path, dpi=120)
        paths.append(path)
    plt.close(fig)
    return paths
