"""Figure of one inflation run: profile with both fits, and the z = 0 slab.

Uses matplotlib's object API with the Agg canvas: no pyplot, no global state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from kappamap.fit import FitResult
from kappamap.models import classical_model, screened_model
from kappamap.profile import Slab

__all__ = ["plot_run"]


def _get(fit: FitResult | Mapping[str, Any], key: str, default: Any = math.nan) -> Any:
    if isinstance(fit, FitResult):
        return getattr(fit, key, default)
    v = fit.get(key, default)
    return default if v is None else v


def _fmt(v: float, err: float | None = None) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    if err is None or not math.isfinite(err):
        return f"{v:.3g}"
    return f"{v:.3g} ± {err:.2g}"


def plot_run(
    profile_ds: xr.Dataset,
    fit_result: FitResult | Mapping[str, Any] | None,
    slab: Slab | None = None,
    title: str = "",
) -> Figure:
    """Two-panel figure: measured ``d_r(r)`` with both fits, and the z = 0 slab.

    Parameters
    ----------
    profile_ds : xarray.Dataset
        From :func:`kappamap.profile.profile_dataset` (``d_r``, ``d_r_sem``,
        ``r_mean`` or ``r``; attributes ``r_out``, ``r_in``).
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
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(1, 2, width_ratios=[1.25, 1.0])

    r = profile_ds["r"].to_numpy()
    if "r_mean" in profile_ds:
        rm = profile_ds["r_mean"].to_numpy()
        r = np.where(np.isfinite(rm), rm, r)
    d = profile_ds["d_r"].to_numpy()
    e = profile_ds["d_r_sem"].to_numpy()
    r_out = float(profile_ds.attrs["r_out"])
    r_in = float(profile_ds.attrs.get("r_in", math.nan))
    ok = np.isfinite(d)
    ax.errorbar(r[ok], d[ok], yerr=np.where(np.isfinite(e[ok]), e[ok], 0.0), fmt="o", ms=3.5,
                color="k", ecolor="0.4", capsize=2, label="shell mean ± s.e.m.")
    if fit_result is not None:
        r0 = r_in if math.isfinite(r_in) and r_in > 0 else max(float(np.nanmin(r)), 1e-3)
        rr = np.linspace(r0, r_out, 400)
        a_c = float(_get(fit_result, "amplitude_classical"))
        if math.isfinite(a_c):
            ax.plot(rr, classical_model(rr, a_c, r_out), "-", color="tab:blue",
                    label=f"classical, χ²/dof = {_fmt(_get(fit_result, 'chi2_red_classical'))}")
        a_s = float(_get(fit_result, "amplitude"))
        k2 = float(_get(fit_result, "kappa2"))
        if math.isfinite(a_s) and math.isfinite(k2):
            kap = _fmt(_get(fit_result, "kappa"), _get(fit_result, "kappa_err"))
            branch = "" if k2 >= 0 else " (imaginary: κ² < 0)"
            ax.plot(rr, screened_model(rr, a_s, k2, r_out), "--", color="tab:red",
                    label=f"screened, κ = {kap} [1/lj length]{branch}\n"
                          f"ΔBIC = {_fmt(_get(fit_result, 'delta_bic'))}, "
                          f"{_get(fit_result, 'response', '')}")
        lo, hi = _get(fit_result, "r_min_fit"), _get(fit_result, "r_max_fit")
        if math.isfinite(lo) and math.isfinite(hi):
            ax.axvspan(lo, hi, color="0.92", zorder=0, label="fitted range")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("r [lj length]")
    ax.set_ylabel("d_r [lj length]")
    ax.set_xlim(0.0, r_out * 1.02)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("shell-averaged radial displacement", fontsize=10)

    if slab is None and "slab_x" in profile_ds:
        slab = Slab(x=profile_ds["slab_x"].to_numpy(), y=profile_ds["slab_y"].to_numpy(),
                    d_r=profile_ds["slab_d_r"].to_numpy(),
                    half_width=float(profile_ds.attrs.get("slab_half_width", math.nan)))
    if slab is not None and len(slab.d_r):
        lim = float(np.nanpercentile(np.abs(slab.d_r), 98)) or 1e-12
        sc = ax2.scatter(slab.x, slab.y, c=slab.d_r, s=6, cmap="RdBu_r", vmin=-lim, vmax=lim,
                         linewidths=0)
        cb = fig.colorbar(sc, ax=ax2)
        cb.set_label("d_r [lj length]")
        ax2.set_title(f"z = 0 slab (|z| < {slab.half_width:g} lj length)", fontsize=10)
    else:
        ax2.text(0.5, 0.5, "no slab data", ha="center", va="center", transform=ax2.transAxes)
    ax2.set_aspect("equal")
    ax2.set_xlim(-r_out, r_out)
    ax2.set_ylim(-r_out, r_out)
    ax2.set_xlabel("x [lj length]")
    ax2.set_ylabel("y [lj length]")
    if title:
        fig.suptitle(title)
    return fig
