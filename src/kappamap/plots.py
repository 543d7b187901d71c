"""Figures that check a fit: one inflation run (:func:`plot_run`) and one seed ensemble (:func:`plot_ensemble`).

Each shows the profile with both fitted models, the residuals normalised by
the shell errors, and two views in which classical and screened responses
differ visibly: ``d_r / d_classical`` (1 for the classical model) and
``r**2 d_r`` (the classical ``1/r**2`` far field is then nearly flat near the
centre and goes to 0 at the wall).  Models are evaluated with each shell's
radial spread, exactly as the fit compares them with the data.

Uses matplotlib's object API with the Agg canvas: no pyplot, no global state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import ErrorbarContainer
from matplotlib.figure import Figure
from numpy.typing import NDArray

from kappamap.fit import FitResult
from kappamap.fit.search import shell_basis
from kappamap.profile import Slab

__all__ = ["plot_run", "plot_ensemble", "FitCurves", "draw_fit_panels"]

CLASSICAL_STYLE = {"color": "tab:blue", "ls": "-"}
SCREENED_STYLE = {"color": "tab:red", "ls": "--"}


def _get(fit: FitResult | Mapping[str, Any], key: str, default: Any = math.nan) -> Any:
    if isinstance(fit, FitResult):
        return getattr(fit, key, default)
    v = fit.get(key, default)
    return default if v is None else v


def _fmt(v: float | None, err: float | None = None) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    if err is None or not math.isfinite(err):
        return f"{v:.3g}"
    return f"{v:.3g} ± {err:.2g}"


class FitCurves:
    """Both fitted models of one profile: amplitudes (dimensionless), kappa2 [lj length**-2], r_out [lj length]."""

    def __init__(self, amplitude_classical: float, amplitude: float, kappa2: float, r_out: float):
        self.a_c, self.a_s, self.k2, self.r_out = amplitude_classical, amplitude, kappa2, r_out

    @classmethod
    def of(cls, fit: FitResult | Mapping[str, Any], r_out: float, seed_index: int | None = None) -> FitCurves:
        """From a fit (its mean amplitudes, or seed ``seed_index``'s of a joint fit, NaN if left out)."""
        a_c, a_s = float(_get(fit, "amplitude_classical")), float(_get(fit, "amplitude"))
        if seed_index is not None:
            ac_list, as_list = _get(fit, "amplitudes_classical", []), _get(fit, "amplitudes", [])
            def pick(values: list[Any]) -> float:
                v = values[seed_index] if seed_index < len(values) else None
                return math.nan if v is None else float(v)

            a_c, a_s = pick(ac_list), pick(as_list)
        return cls(a_c, a_s, float(_get(fit, "kappa2")), r_out)

    @property
    def valid(self) -> bool:
        return all(math.isfinite(v) for v in (self.a_c, self.a_s, self.k2))

    def classical(self, r: NDArray, spread: NDArray | None = None) -> NDArray:
        return self.a_c * shell_basis(np.asarray(r, float), spread, 0.0, self.r_out)

    def screened(self, r: NDArray, spread: NDArray | None = None) -> NDArray:
        return self.a_s * shell_basis(np.asarray(r, float), spread, self.k2, self.r_out)


def draw_fit_panels(axes: Sequence[Axes], r: NDArray, spread: NDArray | None, d: NDArray, e: NDArray,
                    curves: FitCurves | None, r0: float, label: str = "shell mean ± s.e.m.",
                    colour: str = "k", curve_labels: tuple[str | None, str | None] = ("classical", "screened"),
                    fit_range: tuple[float, float] | None = None) -> None:
    """Draw one profile into the four panels (profile, normalised residuals, d_r / d_classical, r^2 d_r).

    Parameters
    ----------
    axes : sequence of 4 Axes
    r, spread, d, e : ndarray, shape (n,)
        Radii, radial spreads, shell means and their errors [lj length].
    curves : FitCurves or None
        The fitted models (None or invalid: data only).
    r0 : float
        Inner end of the model curves [lj length].
    fit_range : (float, float), optional
        Fitted r-range [lj length]; shells outside it are drawn open and grey
        and left out of the residual and ratio panels.
    """
    ax_d, ax_res, ax_ratio, ax_r2 = axes
    ok = np.isfinite(d) & np.isfinite(r)
    r, d = r[ok], d[ok]
    e = np.where(np.isfinite(e[ok]), e[ok], 0.0)
    spread = None if spread is None else np.nan_to_num(spread[ok])
    inside = np.ones(r.shape, bool) if fit_range is None else (
        (r >= fit_range[0] - 1e-9) & (r <= fit_range[1] + 1e-9))
    kw = {"fmt": "o", "ms": 3.0, "color": colour, "ecolor": colour, "elinewidth": 0.8, "capsize": 1.5}
    out_kw = {**kw, "color": "0.6", "ecolor": "0.6", "mfc": "none"}
    for ax, f in ((ax_d, 1.0), (ax_r2, r**2)):
        fv = np.broadcast_to(f, r.shape)
        ax.errorbar(r[inside], (fv * d)[inside], yerr=(fv * e)[inside], label=label if ax is ax_d else None, **kw)
        if (~inside).any():
            ax.errorbar(r[~inside], (fv * d)[~inside], yerr=(fv * e)[~inside],
                        label="not fitted" if ax is ax_d and label and colour == "k" else None, **out_kw)
    if curves is None or not curves.valid:
        return
    rr = np.linspace(r0, curves.r_out, 400)
    cl, sc = curves.classical(rr), curves.screened(rr)
    for ax, f in ((ax_d, 1.0), (ax_r2, rr**2)):
        ax.plot(rr, f * cl, lw=1.2, label=curve_labels[0] if ax is ax_d else None, **CLASSICAL_STYLE)
        ax.plot(rr, f * sc, lw=1.2, label=curve_labels[1] if ax is ax_d else None, **SCREENED_STYLE)
    sp = None if spread is None else spread[inside]
    ri, di, ei = r[inside], d[inside], e[inside]
    shell_c, shell_s = curves.classical(ri, sp), curves.screened(ri, sp)
    with np.errstate(all="ignore"):
        ax_ratio.errorbar(ri, di / shell_c, yerr=ei / np.abs(shell_c), **kw)
        ax_ratio.plot(rr, sc / cl, lw=1.2, **SCREENED_STYLE)
        good = ei > 0
        ax_res.plot(ri[good], ((di - shell_c) / ei)[good], "o-", ms=3, lw=0.7, color=CLASSICAL_STYLE["color"],
                    mfc=colour if colour != "k" else CLASSICAL_STYLE["color"])
        ax_res.plot(ri[good], ((di - shell_s) / ei)[good], "s--", ms=3, lw=0.7, color=SCREENED_STYLE["color"],
                    mfc="none")
    ax_ratio.axhline(1.0, lw=1.2, **CLASSICAL_STYLE)


def _dress(axes: Sequence[Axes], r_out: float, error_note: str) -> None:
    ax_d, ax_res, ax_ratio, ax_r2 = axes
    for ax in axes:
        ax.set_xlim(0.0, r_out * 1.02)
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        ax.set_xlabel("r [lj length]")
    ax_d.set_ylabel("d_r [lj length]")
    ax_d.set_title("shell-averaged radial displacement", fontsize=9)
    ax_res.axhspan(-1.0, 1.0, color="0.9", zorder=0)
    ax_res.set_ylabel("(d_r - model) / s.e.m. [dimensionless]")
    ax_res.set_title(f"residuals: classical (blue), screened (red){error_note}", fontsize=9)
    ax_ratio.set_ylabel("d_r / d_classical [dimensionless]")
    ax_ratio.set_title("relative to the classical fit (classical = 1)", fontsize=9)
    set_ratio_limits(ax_ratio)
    ax_r2.set_ylabel("r² d_r [lj length³]")
    ax_r2.set_title("r² d_r (classical: A (r_out³ - r³))", fontsize=9)


#: a ratio-panel point further than this many robust standard deviations from the points'
#: median is drawn off scale (a triangle at the edge) instead of stretching the axis
OFF_SCALE_SIGMAS = 8.0


def set_ratio_limits(ax: Axes) -> int:
    """y-limits of a ``d_r / d_classical`` panel that hide no data point without cause.

    The limits take in every curve of the panel (the line at 1 included) and the
    central value of every point drawn with ``errorbar``; error bars may run past
    them.  A point further than :data:`OFF_SCALE_SIGMAS` robust standard
    deviations (1.4826 median absolute deviations, at least 0.05) from the
    points' median, as next to a node of ``d_classical``, is left out of the
    limits and drawn as a triangle on the edge it lies beyond, so none is lost.

    Returns
    -------
    int
        The number of points drawn off scale.
    """
    data_lines, skip = [], set()
    for container in ax.containers:
        if isinstance(container, ErrorbarContainer):
            data, caps, _ = container.lines
            if data is not None:
                data_lines.append(data)
                skip.add(data)
            skip.update(caps)
    curves = [np.asarray(line.get_ydata(), float) for line in ax.get_lines() if line not in skip]
    curve_y = np.concatenate(curves + [np.array([1.0])])
    curve_y = curve_y[np.isfinite(curve_y)]
    points = [(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float), line.get_color())
              for line in data_lines]
    all_y = np.concatenate([y for _, y, _ in points] + [np.empty(0)])
    all_y = all_y[np.isfinite(all_y)]
    if all_y.size:
        centre = float(np.median(all_y))
        scale = max(1.4826 * float(np.median(np.abs(all_y - centre))), 0.05)
        fence = (centre - OFF_SCALE_SIGMAS * scale, centre + OFF_SCALE_SIGMAS * scale)
    else:
        fence = (-np.inf, np.inf)
    shown = all_y[(all_y >= fence[0]) & (all_y <= fence[1])]
    lo, hi = float(np.min(np.concatenate([curve_y, shown]))), float(np.max(np.concatenate([curve_y, shown])))
    pad = 0.08 * max(hi - lo, 0.2)
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    off = 0
    for x, y, colour in points:
        for beyond, edge, marker in ((y < fence[0], lo, "v"), (y > fence[1], hi, "^")):
            if beyond.any():
                ax.plot(x[beyond], np.full(int(beyond.sum()), edge), ls="none", marker=marker, ms=6,
                        color=colour, clip_on=False, zorder=5, label=None if off else "off scale")
                off += int(beyond.sum())
    return off


def _fit_text(fit: FitResult | Mapping[str, Any]) -> str:
    k2 = float(_get(fit, "kappa2"))
    branch = "" if not math.isfinite(k2) or k2 >= 0 else " (κ² < 0: decays faster than classical)"
    lo, hi = _get(fit, "kappa_lo"), _get(fit, "kappa_hi")
    interval = f"[{_fmt(lo)}, {_fmt(hi)}]" if math.isfinite(lo) and math.isfinite(hi) else "n/a"
    reason = _get(fit, "reason", "")
    return "\n".join([
        f"class: {_get(fit, 'response', '')}",
        f"κ = {_fmt(_get(fit, 'kappa'))} 1/lj length, interval {interval}{branch}",
        f"ΔBIC = {_fmt(_get(fit, 'delta_bic'))} [dimensionless]",
        f"χ²/dof classical {_fmt(_get(fit, 'chi2_red_classical'))}, screened {_fmt(_get(fit, 'chi2_red_screened'))}",
        f"errors × {_fmt(_get(fit, 'error_scale'))}, {_get(fit, 'covariance', 'diagonal')} shell covariance",
        *([_wrap(str(reason))] if reason else []),
    ])


def _wrap(text: str, width: int = 70) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def _four_panels(fig: Figure, spec: Any) -> list[Axes]:
    sub = spec.subgridspec(2, 2)
    return [fig.add_subplot(sub[0, 0]), fig.add_subplot(sub[1, 0]), fig.add_subplot(sub[0, 1]),
            fig.add_subplot(sub[1, 1])]


def _radius_and_spread(ds: xr.Dataset) -> tuple[NDArray, NDArray | None]:
    r = ds["r"].to_numpy().astype(float)
    spread = None
    if "r_mean" in ds:
        rm = ds["r_mean"].to_numpy().astype(float)
        r = np.where(np.isfinite(rm), rm, r)
        if "r_std" in ds:
            spread = np.where(np.isfinite(rm), ds["r_std"].to_numpy().astype(float), 0.0)
    return r, spread


def plot_run(
    profile_ds: xr.Dataset,
    fit_result: FitResult | Mapping[str, Any] | None,
    slab: Slab | None = None,
    title: str = "",
) -> Figure:
    """One run: profile with both fits, normalised residuals, d_r / d_classical, r² d_r, and the z = 0 slab.

    Parameters
    ----------
    profile_ds : xarray.Dataset
        From :func:`kappamap.profile.profile_dataset` (``d_r``, ``d_r_sem``,
        ``r_mean``/``r_std`` or ``r``; attributes ``r_out``, ``r_in``).
    fit_result : FitResult or mapping or None
        A :class:`~kappamap.fit.FitResult` or its ``to_dict()`` (e.g. read back
        from JSON, NaN as None); None draws no fit curves.
    slab : Slab, optional
        Slab particles; if None the ``slab_x, slab_y, slab_d_r`` variables of
        ``profile_ds`` are used when present.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        With an Agg canvas attached (``fig.savefig`` works).
    """
    fig = Figure(figsize=(15.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=[2.0, 1.0])
    axes = _four_panels(fig, grid[0])
    right = grid[1].subgridspec(2, 1, height_ratios=[0.35, 1.0])
    ax_text, ax_slab = fig.add_subplot(right[0]), fig.add_subplot(right[1])
    ax_text.set_axis_off()
    r, spread = _radius_and_spread(profile_ds)
    d = profile_ds["d_r"].to_numpy()
    e = profile_ds["d_r_sem"].to_numpy()
    r_out = float(profile_ds.attrs["r_out"])
    r_in = float(profile_ds.attrs.get("r_in", math.nan))
    r0 = r_in if math.isfinite(r_in) and r_in > 0 else max(float(np.nanmin(r)), 1e-3)
    curves = None if fit_result is None else FitCurves.of(fit_result, r_out)
    fit_range = None
    if fit_result is not None:
        lo, hi = _get(fit_result, "r_min_fit"), _get(fit_result, "r_max_fit")
        if math.isfinite(lo) and math.isfinite(hi):
            fit_range = (float(lo), float(hi))
            for ax in axes:
                ax.axvspan(lo, hi, color="0.96", zorder=-1)
        ax_text.text(0.0, 1.0, _fit_text(fit_result), transform=ax_text.transAxes, ha="left", va="top",
                     fontsize=8, wrap=True)
    draw_fit_panels(axes, r, spread, d, e, curves, r0, fit_range=fit_range)
    note = "" if fit_result is None or _get(fit_result, "covariance", "diagonal") == "diagonal" else \
        "; shells correlated"
    _dress(axes, r_out, note)
    axes[0].legend(fontsize=7, loc="lower left")
    _draw_slab(fig, ax_slab, profile_ds, slab, r_out)
    if title:
        fig.suptitle(title)
    return fig


def _draw_slab(fig: Figure, ax: Axes, profile_ds: xr.Dataset, slab: Slab | None, r_out: float) -> None:
    if slab is None and "slab_x" in profile_ds:
        slab = Slab(x=profile_ds["slab_x"].to_numpy(), y=profile_ds["slab_y"].to_numpy(),
                    d_r=profile_ds["slab_d_r"].to_numpy(),
                    half_width=float(profile_ds.attrs.get("slab_half_width", math.nan)))
    if slab is not None and len(slab.d_r):
        lim = float(np.nanpercentile(np.abs(slab.d_r), 98)) or 1e-12
        sc = ax.scatter(slab.x, slab.y, c=slab.d_r, s=6, cmap="RdBu_r", vmin=-lim, vmax=lim, linewidths=0)
        fig.colorbar(sc, ax=ax, shrink=0.6).set_label("d_r [lj length]")
        ax.set_title(f"z = 0 slab (|z| < {slab.half_width:g} lj length)", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no slab data", ha="center", va="center", transform=ax.transAxes)
    ax.set_aspect("equal")
    ax.set_xlim(-r_out, r_out)
    ax.set_ylim(-r_out, r_out)
    ax.set_xlabel("x [lj length]")
    ax.set_ylabel("y [lj length]")


SEED_COLOURS = ("k", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")


def plot_ensemble(profiles: Sequence[Mapping[str, Any]], fit: FitResult | Mapping[str, Any],
                  seeds: Sequence[int] | None = None, title: str = "") -> Figure:
    """One seed ensemble: every seed's profile with its joint-fit curves, residuals and the two views.

    Parameters
    ----------
    profiles : sequence of mapping
        The seeds' ``profile`` blocks of their result records (``r``,
        ``r_mean``, ``r_std``, ``d_r``, ``d_r_sem``, ``r_out``, ``r_in``), in
        the order of the joint fit's ``amplitudes``.
    fit : FitResult or mapping
        The joint fit (:func:`kappamap.phasemap.fit_point`).
    seeds : sequence of int, optional
        Seed labels.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(11.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = _four_panels(fig, fig.add_gridspec(1, 1)[0])
    r_out = float(profiles[0]["r_out"]) if profiles else float(_get(fit, "r_out"))
    r_in = float(profiles[0].get("r_in", math.nan)) if profiles else math.nan
    lo, hi = float(_get(fit, "r_min_fit")), float(_get(fit, "r_max_fit"))
    fit_range = (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else None
    for i, prof in enumerate(profiles):
        ds = xr.Dataset({k: ("r", np.asarray(prof[k], dtype=float)) for k in ("r_mean", "r_std", "d_r", "d_r_sem")
                         if k in prof}, coords={"r": np.asarray(prof["r"], dtype=float)})
        r, spread = _radius_and_spread(ds)
        colour = SEED_COLOURS[i % len(SEED_COLOURS)]
        curves = FitCurves.of(fit, r_out, seed_index=i)  # NaN amplitudes (seed left out): no curves
        label = f"seed {seeds[i]}" if seeds is not None else f"seed {i}"
        draw_fit_panels(axes, r, spread, ds["d_r"].to_numpy(), ds["d_r_sem"].to_numpy(),
                        curves, r_in if math.isfinite(r_in) else 0.5, label=label,
                        colour=colour, curve_labels=("classical (per seed)", "screened, joint κ") if i == 0
                        else (None, None), fit_range=fit_range)
    axes[0].text(0.98, 0.97, _fit_text(fit), transform=axes[0].transAxes, ha="right", va="top", fontsize=7,
                 bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.8"})
    _dress(axes, r_out, "")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title or f"joint fit of {len(profiles)} seeds")
    return fig
