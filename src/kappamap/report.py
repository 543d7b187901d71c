"""Figures and the HTML report of the phase map (matplotlib Agg, no global pyplot state)."""

from __future__ import annotations

import base64
import html
import json
import os
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter
from numpy.typing import NDArray

from .fit import DELTA_BIC_ANOMALOUS, DELTA_BIC_QUASI_ELASTIC, MIN_SIGNAL_SNR, P_ACCEPT_CLASSICAL
from .fit.heterogeneity import P_SEEDS_DISAGREE
from .fit.search import shell_basis
from .phasemap import RESPONSE_CODES
from .plots import set_ratio_limits
from .sizescaling import signed_kappa


def classification_rule(delta_bic_anomalous: float = DELTA_BIC_ANOMALOUS,
                        delta_bic_quasi_elastic: float = DELTA_BIC_QUASI_ELASTIC,
                        p_accept_classical: float = P_ACCEPT_CLASSICAL,
                        min_signal_snr: float = MIN_SIGNAL_SNR) -> str:
    """The decision rule in words, with its thresholds (all dimensionless)."""
    return (
        f"Fits are generalised least squares with each run's shell covariance (diagonal d_r_sem where a profile "
        f"has none); a point's seeds are fitted jointly with one kappa2. delta_bic = BIC(classical) - "
        f"BIC(screened), the screened model having one parameter (kappa2) more. If delta_bic > "
        f"{delta_bic_anomalous:g} and kappa is resolved inside the "
        f"search range: anomalous when kappa2 > 0 (dipole screening), fast-decay when kappa2 < 0 (the profile "
        f"decays faster than the classical 1/r^2; not screening, not counted as anomalous). Quasi-elastic if "
        f"delta_bic < {delta_bic_quasi_elastic:g} and the classical fit is acceptable (chi-square p-value "
        f">= {p_accept_classical:g} with the same error scale); undetermined otherwise, or when the signal is "
        f"below {min_signal_snr:g} sigma, or too few shells are usable. Errors are scaled up by sqrt(chi2/dof) "
        f"of the screened fit when that exceeds 1. kappa intervals are profile-likelihood (Delta chi2 = 1) "
        f"intervals, asymmetric near kappa = 0 (for a joint screening call of 3 or more seeds: the jackknife "
        f"over seeds). A joint screening call must survive leaving out each seed in turn, and the seeds must "
        f"agree on kappa (one kappa2 for all against one per seed, likelihood-ratio p >= "
        f"{P_SEEDS_DISAGREE:g}); else the point is undetermined. Their measured error rates are in the table "
        f"below."
    )


def load_calibration() -> dict:
    """The decision rules' measured error rates shipped with the package (``kappamap/data/calibration.json``).

    Made by ``validation/calibration_summary.py`` from the committed validation results:
    counts of false "anomalous" calls on classical truth, of detections and of covering
    kappa intervals, for a single run and a joint fit at every calibrated N (2000 to
    42876), on surrogates, on the seed scatter and on surrogates of new packings, and for a
    single run on Gaussian nulls at every N.
    """
    return json.loads(resources.files("kappamap").joinpath("data/calibration.json").read_text())


def _pct(entry: dict) -> str:
    return f"{100 * entry['count'] / entry['n']:.1f} % ({entry['count']} of {entry['n']})"


def _rate(entry: dict) -> str:
    return f"{100 * entry['count'] / entry['n']:.0f} %"


#: the kinds of nulls of the calibration file, as the report's table names them
NULL_KINDS = (("surrogates", "surrogates"), ("seed_scatter", "seed scatter"),
              ("surrogates_new_packings", "surrogates of new packings (out of sample)"),
              ("surrogates_new_packings_second", "surrogates of a second set of new packings (out of sample)"),
              ("surrogates_new_packings_stiff", "surrogates of new packings of the stiff case (out of sample)"))


def calibration_table(cal: dict) -> str:
    """The rules' measured error rates as an HTML table (numbers from :func:`load_calibration`).

    One row per rule, system size and kind of null (:data:`NULL_KINDS`, those the file has):
    false "anomalous" calls on classical truth, and the detections and covering kappa
    intervals at kappa = 0.3, 0.5, 0.8 per lj length; then a line on the Gaussian nulls.
    """
    kappas = ("0.3", "0.5", "0.8")
    rows = []
    for rule in ("single run", "joint fit"):
        for n_atoms, at in sorted(cal["rules"][rule].items(), key=lambda kv: int(kv[0])):
            for kind, label in NULL_KINDS:
                if kind not in at:
                    continue
                e = at[kind]
                cells = [rule, n_atoms, e.get("label", label), _pct(e["false_anomalous"]),
                         " / ".join(_rate(e["power"][k]) for k in kappas),
                         " / ".join(_rate(e["coverage"][k]) for k in kappas)]
                rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    gauss = cal["gaussian_nulls"]
    worst = max(gauss.values(), key=lambda g: g["false_anomalous"]["count"] / g["false_anomalous"]["n"])
    head = ("<tr><th>rule</th><th>N (spheres)</th><th>nulls</th><th>false anomalous (classical truth)</th>"
            "<th>detected at kappa = 0.3 / 0.5 / 0.8 per lj length</th>"
            "<th>kappa interval covers the truth (nominal 68 %)</th></tr>")
    note = (f"Nulls built from the project's own LAMMPS noise: surrogates (a real run's sign-flipped residual "
            f"plus a known truth) and the seed scatter (each seed's deviation from its point's mean plus a known "
            f"truth). On Gaussian nulls drawn from each run's own error model a single run is called anomalous in "
            f"at most {_pct(worst['false_anomalous'])} at every N from {min(gauss, key=int)} to "
            f"{max(gauss, key=int)}: the excess above is the real noise. Where the nulls fail (points whose seeds "
            f"rearranged unequally) and every other size: docs/error-model.md.")
    return f"<table>{head}{''.join(rows)}</table><p>{html.escape(note)}</p>"


def single_run_false_anomalous(cal: dict, n_atoms: float) -> tuple[float, float] | None:
    """Smallest and largest measured false-anomalous rate of one run at ``n_atoms`` (dimensionless).

    Over the kinds of real-noise nulls of the calibration file at that N (:data:`NULL_KINDS`);
    None when the file has no single-run calibration at that N (no value is interpolated).
    """
    at = cal["rules"]["single run"].get(str(int(n_atoms)))
    if not at:
        return None
    rates = [at[kind]["false_anomalous"]["count"] / at[kind]["false_anomalous"]["n"]
             for kind, _ in NULL_KINDS if kind in at]
    return (min(rates), max(rates)) if rates else None


CLASSIFICATION_RULE = classification_rule()

RESPONSE_NAMES = {code: name for name, code in RESPONSE_CODES.items()}
RESPONSE_COLOURS = {0: "tab:blue", 1: "tab:red", 2: "0.6", 3: "tab:purple"}
#: colours of the curves of the crossover figure: none of them a class colour, so that a curve's
#: markers are never read as a class; 7 colours against 8 markers, so that no two of 56 curves
#: share both
CURVE_COLOURS = ("tab:orange", "tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "k")


def _label(value: float) -> str:
    return f"{value:g}"


SIGNED_KAPPA_LABEL = "signed kappa [1 / lj length]\n(> 0 screened, < 0 fast decay)"


def signed_kappa_interval(table: Mapping[str, Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ends of the signed-kappa interval [1/lj length] of each fit of ``table`` (columns or variables).

    From ``kappa2_lo`` and ``kappa2_hi`` (signed, so an interval that straddles 0 keeps both
    sides); a table without them (summaries made before the size study) gets the unsigned
    ``kappa_lo``, ``kappa_hi`` mirrored onto the fit's branch.
    """
    if "kappa2_lo" in table and "kappa2_hi" in table:
        return signed_kappa(table["kappa2_lo"]), signed_kappa(table["kappa2_hi"])
    lo, hi = np.asarray(table["kappa_lo"], dtype=float), np.asarray(table["kappa_hi"], dtype=float)
    negative = np.asarray(table["kappa2"], dtype=float) < 0
    return np.where(negative, -hi, lo), np.where(negative, -lo, hi)


def phase_map_figure(summary: xr.Dataset) -> Figure:
    """Ensemble phase map: one panel per (n_atoms, drag_ratio, inflation), k_n across, phi up.

    Cell colour is the fraction of seeds classified anomalous (screened, kappa2 > 0);
    the text gives the class of the joint fit of all seeds, its signed kappa
    (:func:`signed_kappa`) with its 68 % interval [1/lj length], delta BIC and the fraction of
    seeds that are fast-decay.  A hatched cell has at least one seed left out of the
    fit (a relaxation did not converge, or the packing is not jammed).
    """
    panels = [(n, d, i) for n in summary.n_atoms.values for d in summary.drag_ratio.values
              for i in summary.inflation.values]
    fig = Figure(figsize=(5.2 * len(panels), 4.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    image = None
    for ax, (n, d, infl) in zip(axes, panels):
        cell = summary.sel(n_atoms=n, drag_ratio=d, inflation=infl)
        frac = cell.anomalous_fraction.transpose("phi", "k_n").values
        image = ax.imshow(frac, origin="lower", cmap="coolwarm", vmin=0.0, vmax=1.0, aspect="auto")
        if "n_seeds_excluded" in cell:
            conv = 1.0 - cell.n_seeds_excluded.transpose("phi", "k_n").values / cell.n_seeds.transpose(
                "phi", "k_n").values
        else:  # a summary written before seeds were left out
            conv = cell.converged_fraction.transpose("phi", "k_n").values
        for iy, phi in enumerate(cell.phi.values):
            for ix, k_n in enumerate(cell.k_n.values):
                sub = cell.sel(phi=phi, k_n=k_n)
                if not np.isfinite(float(sub.n_seeds)):
                    ax.text(ix, iy, "no data", ha="center", va="center", fontsize=8)
                    continue
                name = RESPONSE_NAMES.get(int(sub.response), "undetermined")
                lo, hi = (float(end) for end in signed_kappa_interval(sub))
                text = (f"{name}\nsigned kappa = {float(signed_kappa(sub.kappa2)):.3g}\n[{lo:.3g}, "
                        f"{hi:.3g}]\ndBIC = {float(sub.delta_bic):.1f}\nseeds {int(sub.n_seeds)}"
                        + (f", fast-decay {float(sub.fast_decay_fraction):.2g}"
                           if "fast_decay_fraction" in sub and float(sub.fast_decay_fraction) > 0 else ""))
                ax.text(ix, iy, text, ha="center", va="center", fontsize=7)
                if conv[iy, ix] < 1.0:
                    ax.add_patch(_hatch(ix, iy))
        ax.set_xticks(range(len(cell.k_n)), [_label(v) for v in cell.k_n.values])
        ax.set_yticks(range(len(cell.phi)), [_label(v) for v in cell.phi.values])
        ax.set_xlabel("k_n [lj pressure]")
        ax.set_ylabel("phi [dimensionless]")
        ax.set_title(f"N = {int(n)}, drag ratio {d:g}, inflation {infl:g} %", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=list(axes), label="fraction of seeds anomalous [dimensionless]")
    fig.suptitle("Joint fit of all seeds per point; colour: fraction of seeds anomalous "
                 "(hatched: a seed left out, not converged or not jammed)")
    return fig


def _hatch(ix: int, iy: int):
    from matplotlib.patches import Rectangle

    return Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False, hatch="///", edgecolor="k", linewidth=0)


def _points(summary: xr.Dataset) -> list[dict]:
    """Coordinates of every point of the summary that holds a fit."""
    frame = summary[["n_seeds"]].to_dataframe().reset_index()
    frame = frame[np.isfinite(frame["n_seeds"])]
    return [dict(zip(frame.columns[:-1], row[:-1])) for row in frame.itertuples(index=False)]


def ensemble_profiles_figure(summary: xr.Dataset) -> Figure:
    """Every point: seed-mean profile relative to the joint classical fit, and residuals normalised by its errors.

    Left: ``d_r / d_classical`` [dimensionless] of the seed-mean profile with
    the joint screened fit (seed-mean amplitudes) over the classical one (the
    line at 1 is classical).  Right: ``(d_r - model) / s.e.m.``
    [dimensionless] for both models.  The models are averaged over each
    shell's radial spread, as in the fit; the seed-mean profile and its
    errors are for display (the fit is the joint fit of the seeds).
    """
    points = _points(summary)
    fig = Figure(figsize=(11, 2.6 * max(1, len(points))), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(1, len(points)), 2, squeeze=False)
    for (ax_ratio, ax_res), point in zip(axes, points):
        sub = summary.sel(point)
        r = sub.ensemble_r_mean.values if "ensemble_r_mean" in sub else sub.ensemble_r.values
        r = np.where(np.isfinite(r), r, sub.ensemble_r.values)
        spread = np.nan_to_num(sub.ensemble_r_std.values) if "ensemble_r_std" in sub else None
        d, e = sub.ensemble_d_r.values, sub.ensemble_d_r_sem.values
        r_out = float(sub.r_out)
        a_c, a_s, k2 = float(sub.amplitude_classical), float(sub.amplitude), float(sub.kappa2)
        name = RESPONSE_NAMES.get(int(sub.response), "?")
        label = (f"N {int(point['n_atoms'])}, k_n {point['k_n']:g}, phi {point['phi']:g}, "
                 f"drag {point['drag_ratio']:g}, +{point['inflation']:g} %")
        ok = np.isfinite(d) & np.isfinite(r) & (r > 0) & (r < r_out)
        if "r_min_fit" in sub and np.isfinite(float(sub.r_min_fit)):  # the fitted shells only
            ok &= (r >= float(sub.r_min_fit) - 1e-9) & (r <= float(sub.r_max_fit) + 1e-9)
        if np.isfinite([a_c, a_s, k2, r_out]).all() and ok.any():
            rr = np.linspace(max(float(r[ok].min()) * 0.8, 0.3), r_out, 300)
            with np.errstate(all="ignore"):
                cl_sh = a_c * shell_basis(r[ok], None if spread is None else spread[ok], 0.0, r_out)
                sc_sh = a_s * shell_basis(r[ok], None if spread is None else spread[ok], k2, r_out)
                ax_ratio.errorbar(r[ok], d[ok] / cl_sh, yerr=e[ok] / np.abs(cl_sh), fmt="o", ms=3, color="k",
                                  capsize=1.5, label="seed mean")
                ax_ratio.plot(rr, (a_s * shell_basis(rr, None, k2, r_out)) / (a_c * shell_basis(rr, None, 0.0, r_out)),
                              "--", color="tab:red",
                              label=f"screened, signed kappa = {float(signed_kappa(sub.kappa2)):.3g} 1/lj length")
                ax_res.plot(r[ok], (d[ok] - cl_sh) / e[ok], "o-", ms=3, lw=0.7, color="tab:blue", label="classical")
                ax_res.plot(r[ok], (d[ok] - sc_sh) / e[ok], "s--", ms=3, lw=0.7, color="tab:red", mfc="none",
                            label="screened")
        ax_ratio.axhline(1.0, color="tab:blue", lw=1.0, label="classical")
        ax_res.axhspan(-1, 1, color="0.9", zorder=0)
        ax_res.axhline(0.0, color="0.5", lw=0.5)
        set_ratio_limits(ax_ratio)
        for ax in (ax_ratio, ax_res):
            ax.set_xlabel("r [lj length]", fontsize=8)
            ax.set_xlim(0, r_out * 1.02 if np.isfinite(r_out) else None)
        ax_ratio.set_ylabel("d_r / d_classical [dimensionless]", fontsize=8)
        ax_res.set_ylabel("(d_r - model) / s.e.m. [dimensionless]", fontsize=8)
        ax_ratio.set_title(f"{label}: {name}, dBIC = {float(sub.delta_bic):.1f}", fontsize=7, loc="left")
        ax_res.set_title(f"residuals ({int(sub.n_seeds)} seeds)", fontsize=7, loc="right")
        ax_ratio.legend(fontsize=6)
    return fig




SCATTER_AXES = (
    ("pressure", "wall pressure before inflation [lj pressure]", "log"),
    ("contact_damping_ratio_typical", "contact damping ratio at the mean overlap [dimensionless]", "log"),
    ("nonaffine_fraction", "median non-affine fraction D2min / sum |du|^2 [dimensionless]", "linear"),
)
"""Quantities kappa is plotted against: (variable, axis label, scale)."""


def kappa_scatter_figure(phase_map: xr.Dataset, summary: xr.Dataset) -> Figure:
    """Signed kappa [1/lj length] against pressure, contact damping ratio and non-affine fraction.

    Signed kappa is :func:`signed_kappa` (negative: fast decay).  Small dots are single
    seeds, large points the joint fits of the seed ensembles with their (asymmetric)
    intervals; the colour is the class.  A black cross marks a seed left out of the joint fits (a
    relaxation did not converge, or the packing is not jammed).  A quantity missing from the records is
    stated on its panel, not left blank.
    """
    fig = Figure(figsize=(5.0 * len(SCATTER_AXES), 4.2), layout="constrained")
    axes = fig.subplots(1, len(SCATTER_AXES), squeeze=False)[0]
    seeds = phase_map.to_dataframe().reset_index()
    seeds = seeds[np.isfinite(seeds["kappa"])]
    seeds["signed_kappa"] = signed_kappa(seeds["kappa2"])
    fields = [name for name in ("kappa", "kappa_lo", "kappa_hi", "kappa2", "kappa2_lo", "kappa2_hi", "response")
              if name in summary]
    ensembles = summary[fields + [name for name, _, _ in SCATTER_AXES if name in summary]].to_dataframe().reset_index()
    ensembles = ensembles[np.isfinite(ensembles["kappa"])]
    ensembles["signed_kappa"] = signed_kappa(ensembles["kappa2"])
    ensembles["signed_lo"], ensembles["signed_hi"] = signed_kappa_interval(ensembles)
    for ax, (name, label, scale) in zip(axes, SCATTER_AXES):
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel(SIGNED_KAPPA_LABEL)
        ax.axhline(0.0, color="k", lw=0.5)
        if name not in seeds or not np.isfinite(seeds[name]).any():
            ax.text(0.5, 0.5, f"{name} not recorded", ha="center", va="center", transform=ax.transAxes)
            continue
        for code, colour in RESPONSE_COLOURS.items():
            one = seeds[seeds["response"] == code]
            ax.scatter(one[name], one["signed_kappa"], s=10, color=colour, alpha=0.5, linewidths=0)
            ens = ensembles[ensembles["response"] == code] if name in ensembles else ensembles.iloc[:0]
            yerr = np.clip(np.vstack([ens["signed_kappa"] - ens["signed_lo"], ens["signed_hi"] - ens["signed_kappa"]]),
                           0.0, None)
            ax.errorbar(ens[name], ens["signed_kappa"], yerr=yerr, fmt="o", ms=6, color=colour, mec="k",
                        capsize=2, label=f"{RESPONSE_NAMES[code]} (joint fit)")
        left_out = seeds[seeds["fitted"] == 0] if "fitted" in seeds else seeds[seeds["converged"] == 0]
        ax.scatter(left_out[name], left_out["signed_kappa"], marker="x", s=25, color="k",
                   label="left out (not converged or not jammed)")
        values = seeds[name][np.isfinite(seeds[name])]
        if scale == "log" and (values > 0).all():
            _log_x(ax)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    fig.suptitle("Signed kappa of every seed (dots) and of the joint fit of each point's seeds (points with "
                 "their 68 % intervals), coloured by class")
    return fig


#: a log axis spanning less than this ratio gets plain decimal tick labels ("0.355", not
#: "3.55 x 10^-1"): within a fraction of a decade every label is a minor one
NARROW_LOG_SPAN = 3.0


def _log_x(ax) -> None:
    """Log x axis whose minor-tick labels (drawn when it spans about a decade or less) do not overlap.

    Call it after the data are drawn: the labels depend on the axis' span.
    """
    ax.set_xscale("log")
    ax.tick_params(axis="x", which="minor", labelsize=6, labelrotation=45)
    lo, hi = ax.get_xlim()
    if lo > 0 and hi / lo < NARROW_LOG_SPAN:
        plain = FuncFormatter(lambda value, _pos: f"{value:.4g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> None:
    """Save a figure to ``path`` (format from the suffix)."""
    fig.savefig(path, dpi=dpi)


def run_gallery(phase_map: xr.Dataset, page_dir: str | Path) -> list[tuple[str, str]]:
    """(path of the run's figure relative to ``page_dir``, parameter label) of every run in the map."""
    from .analysis import parameter_label

    table = phase_map[["run_dir", "converged"]].to_dataframe().reset_index()
    table = table[table["run_dir"] != ""]
    return [(os.path.relpath(Path(row.run_dir) / "profile.png", page_dir),
             parameter_label(row.n_atoms, row.k_n, row.phi, row.inflation, row.drag_ratio, row.seed,
                             row.converged == 1))
            for row in table.itertuples()]


def gallery_html(entries: list[tuple[str, str]]) -> str:
    """Thumbnails linking to the per-run figures: (relative path, label) pairs."""
    cells = "".join(
        f'<figure style="display:inline-block;margin:4px;width:300px"><a href="{html.escape(src)}">'
        f'<img src="{html.escape(src)}" loading="lazy" style="width:100%"></a>'
        f'<figcaption style="font-size:70%">{html.escape(label)}</figcaption></figure>'
        for src, label in entries)
    return cells or "<p>no run figures</p>"


def _png_base64(path: str | Path) -> str:
    return base64.b64encode(Path(path).read_bytes()).decode()


def _table(ds: xr.Dataset, names: list[str], required: str = "n_seeds") -> str:
    """HTML table of ``names`` over their dimensions, the rows without ``required`` left out."""
    frame = ds[names].to_dataframe().reset_index()
    frame = frame.dropna(subset=[required]) if required in frame else frame
    head = "".join(
        f"<th>{html.escape(c)}<br><small>{html.escape(str(ds[c].attrs.get('units', '')))}</small></th>"
        for c in frame.columns)
    body = []
    for row in frame.itertuples(index=False):
        cells = []
        for col, value in zip(frame.columns, row):
            if col == "response":
                value = RESPONSE_NAMES.get(int(value), "?")
            elif col == "fit_covariance":
                value = {0: "diagonal", 1: "full", 2: "mixed"}.get(int(value), "?")
            elif isinstance(value, float):
                value = f"{value:.4g}"
            cells.append(f"<td>{html.escape(str(value))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


CROSSOVER_COLUMNS = ("p_star", "p_star_lo", "p_star_hi", "p_star_slope", "p_star_runs", "p_star_points",
                     "p_star_outside_fraction", "p_star_reason")
"""The summary's crossover variables, one row per curve in the report."""


def crossover_table(summary: xr.Dataset) -> str:
    """HTML table of the crossover P*/k_n of every curve (N, k_n, drag ratio, inflation) of ``summary``."""
    names = [c for c in CROSSOVER_COLUMNS if c in summary]
    if "p_star" not in names:
        return "<p>no crossover in the summary</p>"
    # the outer join with the ensembles spans every combination of the curve coordinates: only the
    # curves that were fitted or reported have a run count
    return _table(summary, names, required="p_star_runs")


def html_report(summary: xr.Dataset, phase_map: xr.Dataset, figures: list[str | Path],
                classification_rule: str, gallery: list[tuple[str, str]] | None = None) -> str:
    """An HTML page: the figures (embedded), the ensemble table, the crossover of every curve, the runs
    left out of the fits, and a gallery of the per-run figures (linked by their paths relative to the
    page)."""
    n_runs = int(np.isfinite(phase_map.steps).sum())
    if "excluded_reason" in phase_map:
        reasons = phase_map.excluded_reason.to_dataframe()
        left_out = [(idx, why) for idx, why in reasons["excluded_reason"].items() if why]
    else:  # a phase map written before runs were left out of the fits
        not_converged = phase_map.converged.where(phase_map.converged == 0).to_dataframe().dropna()
        left_out = [(idx, "not converged") for idx in not_converged.index]
    unhealthy = phase_map.healthy.where(phase_map.healthy == 0).to_dataframe().dropna()
    images = "".join(f'<img src="data:image/png;base64,{_png_base64(f)}" style="max-width:100%"><br>'
                     for f in figures)
    flagged = "".join(f"<li>{html.escape(str(idx))}: {html.escape(why)}</li>" for idx, why in left_out) \
        or "<li>none</li>"
    sick = "".join(f"<li>{html.escape(str(idx))}</li>" for idx in unhealthy.index) or "<li>none</li>"
    columns = [c for c in ["response", "kappa", "kappa_lo", "kappa_hi", "kappa2", "delta_bic", "likelihood_ratio",
                           "d0", "n_seeds", "n_seeds_excluded", "n_seeds_used", "anomalous_fraction", "fast_decay_fraction",
                           "converged_fraction", "pressure", "contact_number", "contacts_changed", "fit_notes"]
               if c in summary]
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>kappamap phase map</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse;font-size:80%}}
td,th{{border:1px solid #ccc;padding:2px 6px}}</style></head><body>
<h1>kappamap phase map</h1>
<p>{n_runs} runs; kappamap {html.escape(phase_map.attrs.get('kappamap_version', ''))}
(aggregation code {html.escape(phase_map.attrs.get('aggregation_digest', 'not recorded'))}),
LAMMPS {html.escape(phase_map.attrs.get('lammps_version', ''))}. All quantities in LAMMPS units lj.</p>
<p><b>Classification rule.</b> {html.escape(classification_rule)}</p>
<h2>Error rates of the rules</h2>
{calibration_table(load_calibration())}
<p><b>Ensemble errors.</b> {html.escape(summary.attrs.get('ensemble_sem_note', ''))}</p>
{images}
<h2>Seed ensembles (joint fit of all seeds of a point)</h2>
{_table(summary, columns)}
<h2>Crossover pressure P*/k_n of every curve (fixed N, k_n, drag ratio, inflation; along phi, from the
runs' classes; NaN with the reason where there is none)</h2>
{crossover_table(summary)}
<h2>Runs left out of the joint fits and the crossover (not converged or not jammed; kept in the map,
flagged)</h2><ul>{flagged}</ul>
<h2>Runs that failed the pressure-ratio health check</h2><ul>{sick}</ul>
<h2>Per-run profiles</h2>
{gallery_html(gallery or [])}
</body></html>
"""


def crossover_figure(summary: xr.Dataset, calibration: dict | None = None) -> Figure:
    """The crossover along the pressure: kappa, evidence and anomalous fraction against P/k_n.

    One curve per (N, k_n, drag ratio, inflation): k_n sets the contact damping
    ratio (given in the legend), the packing fraction sets P/k_n.  Panels: the
    joint-fit signed kappa (:func:`signed_kappa`, 1/lj length) with its interval, marker
    fill the class and edge the curve (curve colours are never class colours); the
    joint-fit delta BIC; the fraction of seeds classified
    anomalous with the fitted logistic curve and the crossover P*/k_n (band: its
    bootstrap interval; an arrow marks an open end).  On that panel a grey band (and a
    dashed line at its top) marks, for each N of the figure, the fraction a classical
    response would give: one run's measured false-anomalous rate on the real-noise nulls
    of ``calibration`` (:func:`single_run_false_anomalous`; default the package's,
    :func:`load_calibration`), or a note that the N has none.
    """
    fig = Figure(figsize=(15, 4.4), layout="constrained")
    ax_kappa, ax_bic, ax_frac = fig.subplots(1, 3, sharex=True)
    frame = summary.to_dataframe().reset_index() if "pressure_over_k_n" in summary else None
    if frame is None or not np.isfinite(frame["pressure_over_k_n"]).any():
        for ax in (ax_kappa, ax_bic, ax_frac):
            ax.text(0.5, 0.5, "P/k_n not recorded", ha="center", va="center", transform=ax.transAxes)
        return fig
    frame = frame[np.isfinite(frame["n_seeds"]) & np.isfinite(frame["pressure_over_k_n"])]
    if "anomalous_fraction" in frame:  # points with a fitted run (the others have no class to draw)
        frame = frame[np.isfinite(frame["anomalous_fraction"])]
    if frame.empty:
        for ax in (ax_kappa, ax_bic, ax_frac):
            ax.text(0.5, 0.5, "no fitted run: every run is left out\n(not converged or not jammed)",
                    ha="center", va="center", transform=ax.transAxes)
        return fig
    curves = frame.groupby(["n_atoms", "k_n", "drag_ratio", "inflation"], sort=True)
    markers = "osD^v<>p"
    for index, (key, rows) in enumerate(curves):
        n_atoms, k_n, drag, infl = key
        rows = rows.drop_duplicates("phi").sort_values("pressure_over_k_n")
        zeta = rows["contact_damping_ratio_typical"].mean() if "contact_damping_ratio_typical" in rows else np.nan
        label = (f"N {int(n_atoms)}, k_n {k_n:g} (zeta_n {zeta:.2g}), +{infl:g} %"
                 + (f", drag {drag:g}" if len(summary.drag_ratio) > 1 else ""))
        x = rows["pressure_over_k_n"].to_numpy()
        marker = markers[index % len(markers)]
        colour = CURVE_COLOURS[index % len(CURVE_COLOURS)]
        kappa = signed_kappa(rows["kappa2"])
        kappa_lo, kappa_hi = signed_kappa_interval(rows)
        ax_kappa.plot(x, kappa, "-", color=colour, lw=0.8, alpha=0.6)
        for i, code in enumerate(rows["response"].to_numpy()):
            code = int(code) if np.isfinite(code) else 2
            lo, hi = kappa[i] - kappa_lo[i], kappa_hi[i] - kappa[i]
            ax_kappa.errorbar(x[i], kappa[i], yerr=[[max(lo, 0.0)], [max(hi, 0.0)]],
                              fmt=marker, ms=6, mfc=RESPONSE_COLOURS.get(code, "0.6"), mec=colour, ecolor=colour,
                              capsize=2)
        ax_bic.plot(x, rows["delta_bic"], marker + "-", color=colour, ms=5, lw=0.8)
        ax_frac.plot(x, rows["anomalous_fraction"], marker, color=colour, ms=6, label=label)
        star = summary.sel(n_atoms=n_atoms, k_n=k_n, drag_ratio=drag, inflation=infl)
        p_star, slope = float(star.p_star), float(star.p_star_slope)
        if np.isfinite(p_star):
            grid = np.logspace(np.log10(x.min()), np.log10(x.max()), 200)
            ax_frac.plot(grid, 1.0 / (1.0 + np.exp(-slope * (np.log10(grid) - np.log10(p_star)))), "-",
                         color=colour, lw=1)
            ax_frac.axvline(p_star, color=colour, ls="--", lw=0.8)
            lo, hi = float(star.p_star_lo), float(star.p_star_hi)
            ax_frac.axvspan(lo if np.isfinite(lo) else x.min(), hi if np.isfinite(hi) else x.max(),
                            color=colour, alpha=0.12)
    threshold = DELTA_BIC_ANOMALOUS
    ax_bic.axhline(threshold, color="tab:red", ls=":", lw=1, label=f"anomalous above {threshold:g}")
    ax_bic.axhline(DELTA_BIC_QUASI_ELASTIC, color="tab:blue", ls=":", lw=1,
                   label=f"quasi-elastic below {DELTA_BIC_QUASI_ELASTIC:g}")
    ax_frac.axhline(0.5, color="k", lw=0.5)
    ax_kappa.axhline(0.0, color="k", lw=0.5)
    cal = load_calibration() if calibration is None else calibration
    sizes = sorted(int(n) for n in frame["n_atoms"].unique())
    measured = {n: single_run_false_anomalous(cal, n) for n in sizes}
    uncalibrated = [str(n) for n, rates in measured.items() if rates is None]
    known = {n: rates for n, rates in measured.items() if rates is not None}
    if known:  # one band over the figure's sizes: per N it is in the report's table
        lo, hi = min(r[0] for r in known.values()), max(r[1] for r in known.values())
        ax_frac.axhspan(lo, hi, color="0.5", alpha=0.2, lw=0)
        where = f"N {min(known)}" + (f"-{max(known)}" if len(known) > 1 else "")
        ax_frac.axhline(hi, color="0.4", ls="--", lw=0.8,
                        label=f"one run, classical truth: {100 * lo:.1f}-{100 * hi:.1f} % ({where})")
    if uncalibrated:
        ax_frac.text(0.02, 0.62, "no false-anomalous rate measured at N = " + ", ".join(uncalibrated),
                     transform=ax_frac.transAxes, fontsize=7, color="0.3")
    for ax in (ax_kappa, ax_bic, ax_frac):
        _log_x(ax)
        ax.set_xlabel("P / k_n [dimensionless]")
    ax_kappa.set_ylabel("signed kappa of the joint fit [1 / lj length]\n(> 0 screened, < 0 fast decay)")
    ax_bic.set_ylabel("delta BIC of the joint fit [dimensionless]")
    ax_frac.set_ylabel("fraction of seeds anomalous [dimensionless]")
    ax_frac.set_ylim(-0.05, 1.05)
    # the class legend goes where the fill is the class (kappa), the curves' where the markers are theirs
    handles = [ax_kappa.plot([], [], "o", mfc=c, mec="k", ls="")[0] for c in RESPONSE_COLOURS.values()]
    ax_kappa.legend(handles, [RESPONSE_NAMES[c] for c in RESPONSE_COLOURS], fontsize=7,
                    title="marker fill: class; edge: curve", title_fontsize=7)
    ax_bic.legend(fontsize=7)
    # many curves (the size study has 20): beside the panel, where they hide no point
    many = len(curves) > 8
    placement = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0} if many else {}
    ax_frac.legend(fontsize=6 if many else 7, title="curve (marker and line); grey: measured false rate",
                   title_fontsize=7, **placement)
    fig.suptitle("Crossover along the pressure: dashed line and band = P*/k_n where the fitted anomalous "
                 "fraction crosses one half, with its bootstrap interval over seeds")
    return fig
