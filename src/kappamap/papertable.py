"""The paper's cases beside kappamap's fits of them, in both fit modes of the radii.

Charan, Moshe & Procaccia (arXiv 2209.05311) report single realisations at
N = 42876 (:data:`PAPER_CASES`).  :func:`build_paper_table` finds the runs of
each case among result records, fits all seeds of the case jointly
(:func:`kappamap.phasemap.fit_point`) once with the physical radii and once
with floating radii (:mod:`kappamap.fit.floating`), and puts class, kappa
with its profile-likelihood interval, and d0 beside the paper's values.  The
paper's numbers are data to compare against; nothing here is fitted to them.

``d0`` needs care: the paper's ``(d0, r_in)`` are fit values and only their
combination ``d0 / b(r_in)`` is determined by a profile.  The table therefore
gives kappamap's ``d0`` twice: at the physical inflated radius (``d0``), and
at the paper's ``r_in`` (``d0_at_paper_r_in``), which is the like-for-like
number.

All lengths in lj length, kappa in 1/lj length, k_n in lj pressure,
inflation in percent; classes, delta_bic and seed counts are dimensionless.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from . import __version__
from .fit.classify import RESPONSES
from .models import screened_basis
from .phasemap import fit_options as config_fit_options
from .phasemap import fit_point, read_records, write_netcdf

__all__ = ["PaperCase", "PAPER_CASES", "PAPER", "RADII", "case_members", "build_paper_table",
           "paper_table_frame", "paper_table_markdown", "write_paper_table", "records_from_inputs",
           "options_from_config", "case_figures", "case_slug"]

PAPER = "Charan, Moshe & Procaccia, arXiv 2209.05311"
#: the fit modes of the table's second dimension.
RADII = ("physical", "floating")


@dataclass(frozen=True)
class PaperCase:
    """One case of the paper and its reported fit (lengths in lj length, kappa in 1/lj length).

    ``kappa`` is NaN where the paper fitted the classical model; ``source`` names
    the figure of arXiv 2209.05311; ``note`` any ambiguity of the paper's text.
    """

    name: str
    n_atoms: int
    k_n: float
    phi: float
    inflation: float
    response: str
    kappa: float
    r_in: float
    r_out: float
    d0: float
    source: str
    note: str = ""


PAPER_CASES: tuple[PaperCase, ...] = (
    PaperCase("stiff phi 0.70 +30%", 42876, 2e5, 0.70, 30.0, "quasi-elastic", math.nan, 0.72, 24.29, 0.0789,
              "Fig. qelastic", "classical fit, Eq. (renelas)"),
    PaperCase("soft phi 0.647 +10%", 42876, 2000.0, 0.647, 10.0, "anomalous", 0.887, 1.56, 24.94, 0.0065,
              "Fig. anomalous", "the caption says 10 %, the text 30 %"),
    PaperCase("soft phi 0.647 +30%", 42876, 2000.0, 0.647, 30.0, "anomalous", 0.887, 1.56, 24.94, 0.0065,
              "Fig. anomalous", "the text's variant of the same figure; the paper's values are those of the caption"),
    PaperCase("soft phi 0.649 +30%", 42876, 2000.0, 0.649, 30.0, "anomalous", 0.669, 0.65, 25.35, 0.0394,
              "Fig. anomalous2", "the caption says 30 %, the text 10 %"),
    PaperCase("soft phi 0.649 +10%", 42876, 2000.0, 0.649, 10.0, "anomalous", 0.669, 0.65, 25.35, 0.0394,
              "Fig. anomalous2", "the text's variant of the same figure; the paper's values are those of the caption"),
)

#: FitResult fields of the table, per case and fit mode: (unit, long_name).
FIT_COLUMNS: dict[str, tuple[str, str]] = {
    "kappa": ("1 / lj length", "sqrt(|kappa2|) of the joint fit of all seeds of the case (the branch is the "
                               "sign of kappa2)"),
    "kappa_lo": ("1 / lj length", "lower end of the profile-likelihood interval of sqrt(|kappa2|) (0 when the "
                                  "kappa2 interval contains 0)"),
    "kappa_hi": ("1 / lj length", "upper end of the profile-likelihood interval of sqrt(|kappa2|)"),
    "kappa2": ("1 / lj length^2", "signed kappa squared (negative: modified Bessel branch)"),
    "delta_bic": ("dimensionless", "BIC(classical) - BIC(screened), the parameters of the mode counted"),
    "d0": ("lj length", "screened fit at the physical inflated radius (seed-mean amplitude)"),
    "d0_err": ("lj length", "linearised error of d0"),
    "d0_classical": ("lj length", "classical fit at the physical inflated radius"),
    "r_out_fit": ("lj length", "fitted r_out of the screened model (floating mode; NaN: physical)"),
    "r_in_fit": ("lj length", "radius where the screened fit reaches the imposed displacement (floating)"),
    "r_out_model": ("lj length", "r_out where the screened model vanishes (wall radius, or r_out_fit)"),
    "d0_at_paper_r_in": ("lj length", "screened fit at the paper's r_in (like-for-like with the paper's d0)"),
    "chi2_red_screened": ("dimensionless", "chi2 per degree of freedom of the screened fit"),
    "n_seeds_used": ("dimensionless", "seeds with enough usable shells"),
}


def _close(a: float, b: float, rel: float = 1e-6, abs_: float = 5e-5) -> bool:
    return math.isclose(float(a), float(b), rel_tol=rel, abs_tol=abs_)


def case_members(records: Iterable[Mapping[str, Any]], case: PaperCase,
                 n_atoms: int | None = None) -> list[Mapping[str, Any]]:
    """The records of one case: same n_atoms (``n_atoms``, default the paper's), k_n, phi and inflation.

    Raises
    ------
    ValueError
        If the matching runs have more than one drag ratio (the case would mix protocols).
    """
    n = case.n_atoms if n_atoms is None else int(n_atoms)
    members = [r for r in records
               if int(r["parameters"]["n_atoms"]) == n and _close(r["parameters"]["k_n"], case.k_n)
               and _close(r["parameters"]["phi"], case.phi)
               and _close(r["inflation"]["inflation_percent"], case.inflation)]
    drags = sorted({float(r["parameters"]["drag_ratio"]) for r in members})
    if len(drags) > 1:
        raise ValueError(f"case {case.name!r}: runs with several drag ratios {drags}; pass the records of one")
    return members


def _fit_row(members: list[Mapping[str, Any]], radii: str, case: PaperCase,
             options: Mapping[str, Any]) -> dict[str, Any]:
    if not members:
        return {**{k: math.nan for k in FIT_COLUMNS}, "response": "not run", "fit_notes": "no runs of this case"}
    fit = fit_point(list(members), {**options, "radii": radii})
    r_out_model = fit["r_out_fit"] if radii == "floating" else fit["r_out"]
    row = {k: fit.get(k, math.nan) for k in FIT_COLUMNS if k not in ("r_out_model", "d0_at_paper_r_in")}
    row["r_out_model"] = float(r_out_model)
    row["d0_at_paper_r_in"] = (float(fit["amplitude"] * screened_basis(case.r_in, fit["kappa2"], r_out_model))
                               if math.isfinite(fit["amplitude"]) and math.isfinite(r_out_model) else math.nan)
    row["response"] = fit["response"]
    row["fit_notes"] = "; ".join(filter(None, [fit["reason"], fit["notes"]]))
    return row


def build_paper_table(records: Sequence[Mapping[str, Any]], cases: Sequence[PaperCase] = PAPER_CASES,
                      fit_options: Mapping[str, Any] | None = None, n_atoms: int | None = None) -> xr.Dataset:
    """Class, kappa with its interval and d0 of every paper case, in both fit modes, beside the paper.

    Parameters
    ----------
    records : sequence of mapping
        Result records (``result.json``) holding some or all of the cases' runs.
    cases : sequence of PaperCase
        Default :data:`PAPER_CASES`.
    fit_options : mapping, optional
        Fit options (:func:`kappamap.phasemap.fit_options` of a config's
        ``analysis``); ``radii`` is set by the table.
    n_atoms : int, optional
        Match runs of this size instead of the paper's N = 42876 (e.g. a smaller study).

    Returns
    -------
    xarray.Dataset
        Dimensions ``case`` (the case names) and ``radii`` (:data:`RADII`):
        ``response`` (the class, or "not run"), :data:`FIT_COLUMNS`,
        ``fit_notes``; per case ``n_seeds``, the case's coordinates and the
        paper's ``paper_response``, ``paper_kappa``, ``paper_r_in``,
        ``paper_r_out``, ``paper_d0``, ``paper_source``, ``paper_note``.
    """
    options = {k: v for k, v in (fit_options or {}).items() if k != "radii"}
    fit_rows, case_rows = [], []
    for case in cases:
        members = case_members(records, case, n_atoms)
        for radii in RADII:
            fit_rows.append({"case": case.name, "radii": radii, **_fit_row(members, radii, case, options)})
        seeds = sorted(int(m["parameters"]["seed"]) for m in members)
        case_rows.append({
            "case": case.name, "n_atoms": case.n_atoms if n_atoms is None else int(n_atoms),
            "k_n": case.k_n, "phi": case.phi, "inflation": case.inflation,
            "n_seeds": len(members), "seeds": " ".join(map(str, seeds)),
            "converged_fraction": (float(np.mean([bool(m.get("converged")) for m in members]))
                                   if members else math.nan),
            "paper_response": case.response, "paper_kappa": case.kappa, "paper_r_in": case.r_in,
            "paper_r_out": case.r_out, "paper_d0": case.d0, "paper_source": case.source,
            "paper_note": case.note,
        })
    fits = xr.Dataset.from_dataframe(pd.DataFrame(fit_rows).set_index(["case", "radii"]))
    per_case = xr.Dataset.from_dataframe(pd.DataFrame(case_rows).set_index("case"))
    ds = xr.merge([fits, per_case], join="outer").reindex(case=[c.name for c in cases], radii=list(RADII))
    for name, (units, long_name) in FIT_COLUMNS.items():
        ds[name].attrs.update(units=units, long_name=long_name)
    units = {"n_atoms": "dimensionless", "k_n": "lj pressure", "phi": "dimensionless", "inflation": "percent",
             "n_seeds": "dimensionless", "converged_fraction": "dimensionless",
             "paper_kappa": "1 / lj length", "paper_r_in": "lj length", "paper_r_out": "lj length",
             "paper_d0": "lj length"}
    for name, unit in units.items():
        ds[name].attrs["units"] = unit
    for name in ("response", "fit_notes", "seeds", "paper_response", "paper_source", "paper_note"):
        ds[name] = ds[name].fillna("").astype(str)
    ds["response"].attrs["long_name"] = f"class of the joint fit: one of {', '.join(RESPONSES)}, or 'not run'"
    ds.attrs.update(
        title="kappamap: the paper's cases, both fit modes of the radii, beside the paper's values",
        paper=PAPER, kappamap_version=__version__, units_system="LAMMPS units lj",
        fit_options=json.dumps(options, sort_keys=True, default=str),
        radii_note=("physical: the models vanish at the wall radius, d0 at the inflated radius; floating: r_out "
                    "fitted in both models (one parameter more each in the BIC), r_in_fit where the fit reaches "
                    "the imposed displacement (kappamap.fit.floating)"),
        paper_values_note="single realisations of the paper, no error bars; data to compare against, not targets",
    )
    return ds


def paper_table_frame(ds: xr.Dataset) -> pd.DataFrame:
    """One row per case and fit mode: kappamap's columns, then the paper's (for the CSV)."""
    fit = ds[["response", *FIT_COLUMNS, "fit_notes"]].to_dataframe().reset_index()
    per_case = ds[["n_atoms", "k_n", "phi", "inflation", "n_seeds", "seeds", "paper_response", "paper_kappa",
                   "paper_r_in", "paper_r_out", "paper_d0", "paper_source", "paper_note"]].to_dataframe()
    return fit.merge(per_case.reset_index(), on="case")


def _fmt(v: float, digits: int = 3) -> str:
    return "-" if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v)) else f"{v:.{digits}g}"


def paper_table_markdown(ds: xr.Dataset) -> str:
    """A markdown table: per case and fit mode kappamap's class, kappa [lo, hi], d0, beside the paper."""
    lines = [
        f"The paper's cases ({ds.attrs['paper']}) and kappamap's joint fits of all seeds of each case. "
        "kappa in 1/lj length, lengths in lj length, delta_bic dimensionless. The paper's values are "
        "single realisations without error bars, with r_in and d0 fitted.",
        "",
        "| case | seeds | radii | class | kappa [lo, hi] | delta_bic | d0 at r_in (physical) "
        "| d0 at paper's r_in | r_out of the model | r_in_fit | paper: class, kappa, r_in, r_out, d0 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in ds["case"].values:
        c = ds.sel(case=case)
        paper = (f"{c['paper_response'].item()}, {_fmt(float(c['paper_kappa']))}, {_fmt(float(c['paper_r_in']))}, "
                 f"{_fmt(float(c['paper_r_out']), 4)}, {_fmt(float(c['paper_d0']))}")
        for radii in ds["radii"].values:
            f = c.sel(radii=radii)
            kappa = (f"{_fmt(float(f['kappa']))} [{_fmt(float(f['kappa_lo']))}, {_fmt(float(f['kappa_hi']))}]"
                     if f["response"].item() != "not run" else "-")
            if float(f["kappa2"]) < 0:  # a bare kappa would read as a screening length
                kappa += " (kappa^2 < 0: decays faster than 1/r^2)"
            d0 = (f"{_fmt(float(f['d0']))} ± {_fmt(float(f['d0_err']), 2)}"
                  if math.isfinite(float(f["d0"])) else "-")
            lines.append(f"| {case} | {int(c['n_seeds'])} | {radii} | {f['response'].item()} | {kappa} | "
                         f"{_fmt(float(f['delta_bic']))} | {d0} | {_fmt(float(f['d0_at_paper_r_in']))} | "
                         f"{_fmt(float(f['r_out_model']), 4)} | {_fmt(float(f['r_in_fit']))} | {paper} |")
    notes = [f"- {case}: {ds.sel(case=case)['paper_note'].item()}" for case in ds["case"].values
             if ds.sel(case=case)["paper_note"].item()]
    return "\n".join(lines + ["", "Notes on the paper's values:", *notes]) + "\n"


def case_slug(case: PaperCase) -> str:
    """A file-name part for a case, e.g. ``soft-phi0.649-30pct`` or ``stiff-phi0.7-30pct``."""
    return f"{case.name.split()[0]}-phi{case.phi:g}-{case.inflation:g}pct"


def case_figures(records: Sequence[Mapping[str, Any]], cases: Sequence[PaperCase] = PAPER_CASES,
                 fit_options: Mapping[str, Any] | None = None, n_atoms: int | None = None) -> dict[str, Any]:
    """The joint fit of every case that has runs, drawn seed by seed (physical radii).

    Each figure is :func:`kappamap.plots.plot_ensemble`: every seed's profile with
    the classical fit and the screened fit with the joint kappa, their
    residuals, r^2 d_r and d_r / d_classical.  Returns ``{case name: Figure}``
    for the cases with at least one run.
    """
    from .plots import plot_ensemble

    options = {k: v for k, v in (fit_options or {}).items() if k != "radii"}
    out: dict[str, Any] = {}
    for case in cases:
        members = sorted(case_members(records, case, n_atoms), key=lambda m: int(m["parameters"]["seed"]))
        if not members:
            continue
        fit = fit_point(list(members), {**options, "radii": "physical"})
        seeds = [int(m["parameters"]["seed"]) for m in members]
        out[case.name] = plot_ensemble([m["profile"] for m in members], fit, seeds=seeds,
                                       title=f"{case.name}, N = {members[0]['parameters']['n_atoms']}: "
                                             f"joint fit of seeds {', '.join(map(str, seeds))} "
                                             f"({fit['response']}, delta_bic = {fit['delta_bic']:.3g})")
    return out


def write_paper_table(ds: xr.Dataset, prefix: str | Path) -> list[Path]:
    """Write ``PREFIX.nc``, ``PREFIX.csv`` and ``PREFIX.md``; returns the paths.

    The netCDF file is written atomically; the CSV has one row per case and fit mode.
    """
    prefix = Path(prefix)
    paths = [prefix.with_name(prefix.name + ext) for ext in (".nc", ".csv", ".md")]
    write_netcdf(ds, paths[0])
    paper_table_frame(ds).to_csv(paths[1], index=False)
    paths[2].write_text(paper_table_markdown(ds))
    return paths


def records_from_inputs(paths: Sequence[str | Path], workdir: str | Path = ".") -> list[dict[str, Any]]:
    """Result records from ``result.json`` files and/or phase maps (``*.nc``, via their ``run_dir``).

    A relative ``run_dir`` is taken from ``workdir`` (the workflow's working directory).
    """
    result_paths: list[Path] = []
    for path in map(Path, paths):
        if path.suffix == ".nc":
            with xr.open_dataset(path) as pm:
                if "run_dir" not in pm:
                    raise ValueError(f"{path}: not a phase map (no run_dir variable)")
                dirs = {str(v) for v in np.ravel(pm["run_dir"].values) if str(v)}
            result_paths += sorted(Path(workdir) / d / "result.json" for d in dirs)
        else:
            result_paths.append(path)
    missing = [str(p) for p in result_paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"result records not found: {missing[:3]}{' ...' if len(missing) > 3 else ''}")
    return read_records(result_paths)


def options_from_config(config: Mapping[str, Any] | None) -> dict[str, Any]:
    """Fit options of a config's ``analysis`` section (without ``radii``, which the table sets)."""
    return {k: v for k, v in config_fit_options((config or {}).get("analysis")).items() if k != "radii"}
