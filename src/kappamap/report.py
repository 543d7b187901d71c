"""Figures and the HTML report of the phase map (matplotlib Agg, no global pyplot state)."""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from .fit import DELTA_BIC_ANOMALOUS, DELTA_BIC_QUASI_ELASTIC, MIN_SIGNAL_SNR, P_ACCEPT_CLASSICAL
from .phasemap import RESPONSE_CODES

CLASSIFICATION_RULE = (
    f"delta_bic = BIC(classical) - BIC(screened). Anomalous if delta_bic > {DELTA_BIC_ANOMALOUS:g} "
    f"(strong evidence for screening, Kass & Raftery 1995) and kappa is resolved inside the search range; "
    f"quasi-elastic if delta_bic < {DELTA_BIC_QUASI_ELASTIC:g} and the classical fit is acceptable "
    f"(chi-square p-value >= {P_ACCEPT_CLASSICAL:g}); undetermined otherwise, or when the profile's "
    f"signal is below {MIN_SIGNAL_SNR:g} sigma, or too few shells are usable. Errors are scaled up by "
    f"sqrt(chi2/dof) of the screened fit when that exceeds 1."
)

RESPONSE_NAMES = {code: name for name, code in RESPONSE_CODES.items()}
RESPONSE_COLOURS = {0: "tab:blue", 1: "tab:red", 2: "0.6"}


def _label(value: float) -> str:
    return f"{value:g}"


def phase_map_figure(summary: xr.Dataset) -> Figure:
    """Ensemble phase map: one panel per (n_atoms, drag_ratio, inflation), k_n across, phi up.

    Cell colour is the fraction of seeds classified anomalous; the text gives the
    ensemble class, kappa +- kappa_err [1/lj length] and delta BIC.  A hatched
    cell has at least one seed whose relaxation did not converge.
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
        conv = cell.converged_fraction.transpose("phi", "k_n").values
        for iy, phi in enumerate(cell.phi.values):
            for ix, k_n in enumerate(cell.k_n.values):
                sub = cell.sel(phi=phi, k_n=k_n)
                if not np.isfinite(float(sub.n_seeds)):
                    ax.text(ix, iy, "no data", ha="center", va="center", fontsize=8)
                    continue
                name = RESPONSE_NAMES.get(int(sub.response), "undetermined")
                text = (f"{name}\nkappa = {float(sub.kappa):.3g} +- {float(sub.kappa_err):.2g}\n"
                        f"dBIC = {float(sub.delta_bic):.1f}\nseeds {int(sub.n_seeds)}")
                ax.text(ix, iy, text, ha="center", va="center", fontsize=7)
                if conv[iy, ix] < 1.0:
                    ax.add_patch(_hatch(ix, iy))
        ax.set_xticks(range(len(cell.k_n)), [_label(v) for v in cell.k_n.values])
        ax.set_yticks(range(len(cell.phi)), [_label(v) for v in cell.phi.values])
        ax.set_xlabel("k_n [lj force / lj length^1.5]")
        ax.set_ylabel("phi [dimensionless]")
        ax.set_title(f"N = {int(n)}, drag ratio {d:g}, inflation {infl:g} %", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=list(axes), label="fraction of seeds anomalous [dimensionless]")
    fig.suptitle("Seed-ensemble response (hatched: a relaxation did not converge)")
    return fig


def _hatch(ix: int, iy: int):
    from matplotlib.patches import Rectangle

    return Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False, hatch="///", edgecolor="k", linewidth=0)


def ensemble_profiles_figure(summary: xr.Dataset) -> Figure:
    """Seed-averaged profiles d_r(r) [lj length], one panel per (phi, inflation), one line per k_n."""
    rows = [(p, i) for p in summary.phi.values for i in summary.inflation.values]
    fig = Figure(figsize=(9, 3.0 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, (phi, infl) in zip(axes, rows):
        for n in summary.n_atoms.values:
            for d in summary.drag_ratio.values:
                for k_n in summary.k_n.values:
                    sub = summary.sel(n_atoms=n, drag_ratio=d, phi=phi, inflation=infl, k_n=k_n)
                    r = sub.ensemble_r.values
                    if not np.isfinite(r).any():
                        continue
                    ax.errorbar(r, sub.ensemble_d_r.values, yerr=sub.ensemble_d_r_sem.values, marker="o",
                                ms=3, capsize=2, lw=1,
                                label=f"k_n {k_n:g}, N {int(n)}, drag {d:g}: "
                                      f"{RESPONSE_NAMES.get(int(sub.response), '?')}")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlabel("r [lj length]")
        ax.set_ylabel("d_r [lj length]")
        ax.set_title(f"phi = {phi:g}, inflation {infl:g} %", fontsize=9)
        ax.legend(fontsize=7)
    return fig


SCATTER_AXES = (
    ("pressure", "wall pressure before inflation [lj pressure]", "log"),
    ("contact_damping_ratio_typical", "contact damping ratio at the mean overlap [dimensionless]", "log"),
    ("nonaffine_fraction", "median non-affine fraction D2min / sum |du|^2 [dimensionless]", "linear"),
)
"""Quantities kappa is plotted against: (variable, axis label, scale)."""


def kappa_scatter_figure(phase_map: xr.Dataset, summary: xr.Dataset) -> Figure:
    """kappa [1/lj length] against pressure, contact damping ratio and non-affine fraction.

    Small dots are single seeds, large points with error bars the seed
    ensembles; the colour is the class.  A black cross marks a seed whose
    relaxation did not converge.  A quantity missing from the records is
    stated on its panel, not left blank.
    """
    fig = Figure(figsize=(5.0 * len(SCATTER_AXES), 4.2), layout="constrained")
    axes = fig.subplots(1, len(SCATTER_AXES), squeeze=False)[0]
    seeds = phase_map.to_dataframe().reset_index()
    seeds = seeds[np.isfinite(seeds["kappa"])]
    ensembles = summary[["kappa", "kappa_err", "response"]
                        + [name for name, _, _ in SCATTER_AXES if name in summary]].to_dataframe().reset_index()
    ensembles = ensembles[np.isfinite(ensembles["kappa"])]
    for ax, (name, label, scale) in zip(axes, SCATTER_AXES):
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel("kappa [1 / lj length]")
        if name not in seeds or not np.isfinite(seeds[name]).any():
            ax.text(0.5, 0.5, f"{name} not recorded", ha="center", va="center", transform=ax.transAxes)
            continue
        for code, colour in RESPONSE_COLOURS.items():
            one = seeds[seeds["response"] == code]
            ax.scatter(one[name], one["kappa"], s=10, color=colour, alpha=0.5, linewidths=0)
            ens = ensembles[ensembles["response"] == code] if name in ensembles else ensembles.iloc[:0]
            ax.errorbar(ens[name], ens["kappa"], yerr=ens["kappa_err"], fmt="o", ms=6, color=colour, mec="k",
                        capsize=2, label=f"{RESPONSE_NAMES[code]} (ensemble)")
        unconverged = seeds[seeds["converged"] == 0]
        ax.scatter(unconverged[name], unconverged["kappa"], marker="x", s=25, color="k", label="not converged")
        values = seeds[name][np.isfinite(seeds[name])]
        if scale == "log" and (values > 0).all():
            ax.set_xscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle("kappa of every seed (dots) and of the seed ensembles (points with errors), coloured by class")
    return fig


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


def _table(ds: xr.Dataset, names: list[str]) -> str:
    frame = ds[names].to_dataframe().reset_index()
    frame = frame.dropna(subset=["n_seeds"]) if "n_seeds" in frame else frame
    head = "".join(
        f"<th>{html.escape(c)}<br><small>{html.escape(str(ds[c].attrs.get('units', '')))}</small></th>"
        for c in frame.columns)
    body = []
    for row in frame.itertuples(index=False):
        cells = []
        for col, value in zip(frame.columns, row):
            if col == "response":
                value = RESPONSE_NAMES.get(int(value), "?")
            elif isinstance(value, float):
                value = f"{value:.4g}"
            cells.append(f"<td>{html.escape(str(value))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def html_report(summary: xr.Dataset, phase_map: xr.Dataset, figures: list[str | Path],
                classification_rule: str, gallery: list[tuple[str, str]] | None = None) -> str:
    """An HTML page: the figures (embedded), the ensemble table, the non-converged runs, and a
    gallery of the per-run figures (linked by their paths relative to the page)."""
    n_runs = int(np.isfinite(phase_map.steps).sum())
    not_converged = phase_map.converged.where(phase_map.converged == 0).to_dataframe().dropna()
    unhealthy = phase_map.healthy.where(phase_map.healthy == 0).to_dataframe().dropna()
    images = "".join(f'<img src="data:image/png;base64,{_png_base64(f)}" style="max-width:100%"><br>'
                     for f in figures)
    flagged = "".join(f"<li>{html.escape(str(idx))}</li>" for idx in not_converged.index) or "<li>none</li>"
    sick = "".join(f"<li>{html.escape(str(idx))}</li>" for idx in unhealthy.index) or "<li>none</li>"
    columns = ["response", "kappa", "kappa_err", "kappa2", "delta_bic", "d0", "n_seeds",
               "anomalous_fraction", "converged_fraction", "pressure", "contact_number", "contacts_changed"]
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>kappamap phase map</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse;font-size:80%}}
td,th{{border:1px solid #ccc;padding:2px 6px}}</style></head><body>
<h1>kappamap phase map</h1>
<p>{n_runs} runs; kappamap {html.escape(phase_map.attrs.get('kappamap_version', ''))},
LAMMPS {html.escape(phase_map.attrs.get('lammps_version', ''))}. All quantities in LAMMPS units lj.</p>
<p><b>Classification rule.</b> {html.escape(classification_rule)}</p>
<p><b>Ensemble errors.</b> {html.escape(summary.attrs.get('ensemble_sem_note', ''))}</p>
{images}
<h2>Seed ensembles</h2>
{_table(summary, columns)}
<h2>Runs that did not converge (kept in the map, flagged)</h2><ul>{flagged}</ul>
<h2>Runs that failed the pressure-ratio health check</h2><ul>{sick}</ul>
<h2>Per-run profiles</h2>
{gallery_html(gallery or [])}
</body></html>
"""
