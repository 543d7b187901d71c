"""The phase map: per-run results combined by their coordinates, and seed ensembles.

Each run's ``result.json`` is self-describing: its parameters (the sweep
coordinates), the simulation record, the fit and the shell profile.  The map
is built from those values alone, never from file names.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import gc
import itertools
import json
import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr
from xarray.core import dtypes as xr_dtypes

from . import __version__
from .codedigest import aggregation_digest, analysis_digest
from .crossover import CROSSOVER_ATTRS, CURVE_DIMS, crossover_table
from .fit import RESPONSES, fit_joint, profile_input
from .fit.classify import DecisionRule

DIMS = ("n_atoms", "k_n", "phi", "drag_ratio", "inflation", "seed")
"""Dimensions of the phase map (sweep coordinates)."""
ENSEMBLE_DIMS = DIMS[:-1]

RESPONSE_CODES = {name: code for code, name in enumerate(RESPONSES)}
"""Integer codes of the ``response`` variable (CF flag_values / flag_meanings):
0 quasi-elastic, 1 anomalous (screened, kappa2 > 0), 2 undetermined, 3 fast-decay
(kappa2 < 0: decays faster than classical; not screening, not anomalous)."""
COVARIANCE_CODES = {"diagonal": 0, "full": 1, "mixed": 2}
"""Integer codes of ``fit_covariance``: the errors a fit used (see :class:`kappamap.fit.FitResult`)."""
FILL_INT = -1

COORD_ATTRS: dict[str, tuple[str, str]] = {
    "n_atoms": ("dimensionless", "number of spheres (centre included)"),
    "k_n": ("lj pressure", "Hertz contact stiffness K_n (force k_n delta sqrt(delta R_eff))"),
    "phi": ("dimensionless", "target packing fraction"),
    "drag_ratio": ("dimensionless", "drag damping ratio gamma_drag / (2 sqrt(m k_n))"),
    "inflation": ("percent", "growth of the centre sphere's radius"),
    "seed": ("dimensionless", "seed of the random starting configuration"),
    "shell": ("dimensionless", "index of the radial shell of the display profile, from the centre"),
}

# name: (path in the result record, units, long_name)
VARIABLES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "kappa": (("fit", "kappa"), "1 / lj length", "sqrt(|kappa2|): the screening inverse length when kappa2 > 0 "
                                                   "(the branch is the sign of kappa2)"),
    "kappa_err": (("fit", "kappa_err"), "1 / lj length",
                  "half-width of the smallest symmetric error bar holding [kappa_lo, kappa_hi]"),
    "kappa_lo": (("fit", "kappa_lo"), "1 / lj length", "lower end of the profile-likelihood interval of "
                 "sqrt(|kappa2|) (0 when the kappa2 interval contains 0)"),
    "kappa_hi": (("fit", "kappa_hi"), "1 / lj length", "upper end of the profile-likelihood interval of "
                 "sqrt(|kappa2|)"),
    "likelihood_ratio": (("fit", "likelihood_ratio"), "dimensionless",
                         "(chi2_classical - chi2_screened) / error_scale^2"),
    "error_scale": (("fit", "error_scale"), "dimensionless", "factor the stated errors were scaled up by"),
    "kappa2": (("fit", "kappa2"), "1 / lj length^2", "signed kappa squared (negative: modified Bessel branch)"),
    "delta_bic": (("fit", "delta_bic"), "dimensionless", "BIC(classical) - BIC(screened)"),
    "d0": (("fit", "d0"), "lj length", "screened fit at the physical inner radius"),
    "d0_classical": (("fit", "d0_classical"), "lj length", "classical fit at the physical inner radius"),
    "chi2_classical": (("fit", "chi2_classical"), "dimensionless", "chi-square of the classical fit"),
    "chi2_screened": (("fit", "chi2_screened"), "dimensionless", "chi-square of the screened fit"),
    "n_shells": (("fit", "n_shells"), "dimensionless", "shells used in the fits"),
    "r_in": (("inflation", "r_in"), "lj length", "radius of the inflated centre sphere"),
    "r_out": (("derived", "r_out"), "lj length", "wall radius"),
    "pressure": (("pack", "pressure_wall"), "lj pressure", "wall pressure of the packing before inflation"),
    "pressure_over_k_n": (("pack", "pressure_over_k_n"), "dimensionless",
                          "wall pressure over k_n of the packing before inflation"),
    "excess_contact_number": (("pack", "excess_contact_number"), "dimensionless",
                              "Z - 6, Z without rattlers (packing)"),
    "pressure_virial": (("pack", "pressure_virial"), "lj pressure", "pair virial pressure before inflation"),
    "pressure_after": (("inflation", "pressure_wall"), "lj pressure", "wall pressure after inflation"),
    "pressure_ratio_deviation": (("pack", "pressure_ratio_deviation"), "dimensionless",
                                 "virial/wall pressure ratio relative to force balance, minus 1 (packing)"),
    "contact_number": (("pack", "contact_number"), "dimensionless", "mean contact number Z without rattlers (packing)"),
    "contact_number_with_rattlers": (("pack", "contact_number_with_rattlers"), "dimensionless",
                                     "mean contact number Z with rattlers (packing)"),
    "rattler_fraction": (("pack", "rattler_fraction"), "dimensionless", "fraction of rattlers (packing)"),
    "contacts_changed": (("inflation", "contacts_changed"), "dimensionless",
                         "contacts broken plus made by the inflation"),
    "contacts_broken": (("inflation", "contacts_broken"), "dimensionless", "contacts broken by the inflation"),
    "contacts_made": (("inflation", "contacts_made"), "dimensionless", "contacts made by the inflation"),
    "contacts_changed_fraction": (("inflation", "contacts_changed_fraction"), "dimensionless",
                                  "contacts changed over contacts before inflation"),
    "contact_damping_ratio": (("derived", "contact_damping_ratio"), "dimensionless",
                              "contact damping ratio gamma_n sqrt(m_eff / k_n) / 2 (Hertz factor 1)"),
    "contact_damping_ratio_typical": (("derived", "contact_damping_ratio_typical"), "dimensionless",
                                      "contact damping ratio at the mean delta R_eff of the packing"),
    "gamma_drag": (("derived", "gamma_drag"), "lj mass / lj time", "fix viscous coefficient"),
    "timestep": (("derived", "dt"), "lj time", "time step"),
    "d2min_mean": (("plasticity", "d2min_mean"), "lj length^2",
                   "mean non-affine displacement D2min of the inflation (centre excluded)"),
    "nonaffine_fraction": (("plasticity", "nonaffine_fraction_median"), "dimensionless",
                           "median over spheres of D2min / sum of squared relative displacements"),
    "final_max_force": (("inflation", "final_max_force"), "lj force", "largest force after the re-relaxation"),
    "pack_final_max_force": (("pack", "final_max_force"), "lj force", "largest force after the packing's relaxation"),
    "steps": (("inflation", "steps"), "time steps", "steps of the re-relaxation"),
    "pack_steps": (("pack", "steps"), "time steps", "steps of the packing's relaxation"),
    "seconds": (("inflation", "lammps_wall_seconds"), "s", "wall time of the inflation's LAMMPS run"),
    "pack_seconds": (("pack", "lammps_wall_seconds"), "s", "wall time of the packing's LAMMPS run"),
}
FLAGS = {
    "converged": ("converged",),
    "healthy": ("healthy",),
    "jammed": ("pack", "jammed"),
}
TEXT_VARIABLES: dict[str, tuple[tuple[str, ...], str]] = {
    "stop_reason": (("inflation", "stop_reason"), "why the inflation's relaxation stopped (LAMMPS's words "
                                                  "for FIRE)"),
    "pack_stop_reason": (("pack", "stop_reason"), "why the packing's relaxation stopped"),
    "templates_digest": (("inflation", "templates_digest"), "fingerprint of the LAMMPS input templates that "
                                                          "ran the inflation (empty: not recorded)"),
    "pack_templates_digest": (("pack", "templates_digest"), "fingerprint of the LAMMPS input templates that "
                                                            "made the packing (empty: not recorded)"),
    "analysis_digest": (("analysis_digest",), "fingerprint of the package code that analysed the run "
                                              "(kappamap.codedigest; empty: not recorded)"),
}
"""String variables of the phase map (empty where a record lacks them)."""


class StaleAnalysisError(ValueError):
    """Run records analysed by other analysis code than the installed package's."""


def stale_analyses(records: Sequence[Mapping[str, Any]], digest: str) -> list[tuple[str, str]]:
    """``(run_dir, recorded digest)`` of every record not analysed by the analysis code ``digest``.

    A record without ``analysis_digest`` (made before it was recorded) counts as stale,
    with the recorded digest ``"not recorded"``.
    """
    out = []
    for position, record in enumerate(records):
        recorded = record.get("analysis_digest")
        if recorded != digest:
            out.append((str(record.get("run_dir", f"record #{position}")), str(recorded or "not recorded")))
    return out


def require_current_analyses(records: Sequence[Mapping[str, Any]], digest: str | None = None) -> None:
    """Raise :class:`StaleAnalysisError` unless every record was analysed by the analysis code ``digest``.

    ``digest`` defaults to the installed package's (:func:`kappamap.codedigest.analysis_digest`).
    Snakemake reruns the analyses after a change of that code (a params trigger), but
    only where its metadata (``.snakemake/``) knows the outputs: a phase map of records
    from other code would mix two analyses silently.
    """
    digest = digest or analysis_digest()
    stale = stale_analyses(records, digest)
    if stale:
        run_dir, recorded = stale[0]
        raise StaleAnalysisError(
            f"{len(stale)} of {len(records)} run records were analysed by other analysis code than the "
            f"installed kappamap's ({digest}), for example {run_dir} (analysis code {recorded}). Snakemake "
            f"reruns the analyses after a code change only where its metadata in .snakemake/ knows the "
            f"outputs (not for results copied from elsewhere) and while --rerun-triggers includes params. "
            f"Analyse them again, without LAMMPS: snakemake --forcerun analyse, with the options and "
            f"--configfile of the sweep")


def exclusion_reason(record: Mapping[str, Any]) -> str:
    """Why a run is left out of the joint fits and the crossover; empty when it is fitted.

    A run is left out when a relaxation did not converge (the stop reasons are named) or
    when its packing is not jammed (:func:`kappamap.simulate.jamming_check`).  Records
    made before the jamming check count as jammed.  The run stays in the phase map with
    its own fit and its flags.
    """
    reasons = []
    if not record.get("converged"):
        stops = ", ".join(f"{stage}: {_get(record, (stage, 'stop_reason')) or 'unknown'}"
                          for stage in ("pack", "inflation")
                          if not _get(record, (stage, "converged")))
        reasons.append(f"not converged ({stops or 'no convergence flag'})")
    if _get(record, ("pack", "jammed")) is False:
        reasons.append("packing not jammed")
    return "; ".join(reasons)


FIT_OPTION_KEYS = ("min_count", "r_min", "r_max", "inflate_errors", "cov_eigen_floor", "radii",
                   *DecisionRule().as_dict())
"""Keys of a config's ``analysis`` section that are fit options (decision thresholds included)."""


def fit_options(analysis: Mapping[str, Any] | None) -> dict[str, Any]:
    """The fit options (:func:`kappamap.fit.fit_profile`) of a config's ``analysis`` section."""
    return {k: v for k, v in (analysis or {}).items() if k in FIT_OPTION_KEYS}


def _get(record: Mapping[str, Any], path: tuple[str, ...]) -> Any:
    value: Any = record
    for key in path:
        # records parsed from JSON are plain dicts: test their type directly, as the generic
        # Mapping check costs more than the lookup (about 10^6 lookups per 10^4 records)
        if (type(value) is not dict and not isinstance(value, Mapping)) or key not in value:
            return None
        value = value[key]
    return value


def _seed_mean(members: list[Mapping[str, Any]], path: tuple[str, ...]) -> float:
    """Mean over seeds of one record value; NaN where no seed recorded it."""
    values = np.array([float(v) for v in (_get(m, path) for m in members) if v is not None])
    if not (values.size and np.isfinite(values).any()):
        return float("nan")
    # np.nanmean's arithmetic (NaN as 0 in the sum, divided by the count of the others) without
    # its overhead, which was 0.1 s of the summary of 10^4 runs
    kept = ~np.isnan(values)
    return float(np.add.reduce(np.where(kept, values, 0.0)) / np.count_nonzero(kept))


def _seed_extremes(members: list[Mapping[str, Any]], path: tuple[str, ...]) -> tuple[float, float]:
    """Smallest and largest value over seeds of one record value; NaN where no seed recorded it."""
    values = [float(v) for v in (_get(m, path) for m in members) if v is not None]
    values = [v for v in values if math.isfinite(v)]
    return (min(values), max(values)) if values else (float("nan"), float("nan"))


def _coordinates(record: Mapping[str, Any]) -> dict[str, Any]:
    params = record["parameters"]
    coords = {k: params[k] for k in DIMS if k not in ("inflation",)}
    coords["inflation"] = record["inflation"]["inflation_percent"]
    return coords


def record_response(record: Mapping[str, Any]) -> str:
    """The class of a run's own fit.

    Records written before the fast-decay class existed called every strong
    kappa2 != 0 "anomalous"; with kappa2 < 0 that is "fast-decay" under the
    same thresholds, so it is read as such.
    """
    response = _get(record, ("fit", "response"))
    kappa2 = _get(record, ("fit", "kappa2"))
    if response == "anomalous" and kappa2 is not None and float(kappa2) < 0:
        return "fast-decay"
    return response if response in RESPONSE_CODES else "undetermined"


def record_row(record: Mapping[str, Any]) -> dict[str, Any]:
    """One flat row of the phase map from a run's result record."""
    row = _coordinates(record)
    for name, (path, _, _) in VARIABLES.items():
        value = _get(record, path)
        row[name] = np.nan if value is None else float(value)
    for name, path in FLAGS.items():
        value = _get(record, path)
        row[name] = FILL_INT if value is None else int(bool(value))
    for name, (path, _) in TEXT_VARIABLES.items():
        value = _get(record, path)
        row[name] = "" if value is None else str(value)
    row["excluded_reason"] = exclusion_reason(record)
    row["fitted"] = int(not row["excluded_reason"])
    response = record_response(record)
    row["response"] = RESPONSE_CODES.get(response, RESPONSE_CODES["undetermined"])
    row["fit_covariance"] = COVARIANCE_CODES.get(_get(record, ("fit", "covariance")), COVARIANCE_CODES["diagonal"])
    row["lammps_version"] = record.get("lammps_version", "unknown")
    row["run_dir"] = str(record.get("run_dir", ""))
    return row


def dataset_from_table(table: pd.DataFrame) -> xr.Dataset:
    """``xarray.Dataset.from_dataframe(table)`` for a table on a MultiIndex, built in one step.

    The same result (coordinates from the index levels, missing cells filled with
    NaN after promoting the dtype, kept dtypes when no cell is missing), but all
    variables are handed to one ``Dataset`` constructor: ``from_dataframe`` adds
    them one by one, and every addition re-aligns and copies the whole dataset.

    Parameters
    ----------
    table : pandas.DataFrame
        Unique MultiIndex (the dimensions); one column per variable.
    """
    idx = table.index
    if not isinstance(idx, pd.MultiIndex) or not idx.is_unique or not table.columns.is_unique:
        return xr.Dataset.from_dataframe(table)  # the general case, rare here
    idx = idx.remove_unused_levels()
    dims = tuple(idx.names)
    shape = tuple(level.size for level in idx.levels)
    indexer = tuple(idx.codes)
    missing = int(np.prod(shape)) > len(idx)
    data_vars = {}
    for name, column in table.items():
        values = np.asarray(column)
        if missing:
            dtype, fill_value = xr_dtypes.maybe_promote(values.dtype)
            data = np.full(shape, fill_value, dtype)
        else:
            data = np.zeros(shape, values.dtype)
        data[indexer] = values
        data_vars[name] = (dims, data)
    coords = {dim: (dim, np.asarray(level)) for dim, level in zip(dims, idx.levels)}
    return xr.Dataset(data_vars, coords=coords)


def label_coordinates(ds: xr.Dataset) -> xr.Dataset:
    """Set the ``units`` and ``long_name`` of every coordinate of ``ds`` named in :data:`COORD_ATTRS` (in place)."""
    for name, (units, long_name) in COORD_ATTRS.items():
        if name in ds.coords:
            ds[name].attrs.update(units=units, long_name=long_name)
    return ds


def _annotate(ds: xr.Dataset) -> xr.Dataset:
    label_coordinates(ds)
    for name, (_, units, long_name) in VARIABLES.items():
        if name in ds:
            ds[name].attrs.update(units=units, long_name=long_name)
    return ds


def _flag_variable(values: xr.DataArray, meanings: list[str], long_name: str) -> xr.DataArray:
    out = values.fillna(FILL_INT).astype(np.int8)
    out.attrs.update(
        long_name=long_name, units="dimensionless",
        flag_values=np.arange(len(meanings), dtype=np.int8), flag_meanings=" ".join(meanings),
    )
    out.encoding["_FillValue"] = np.int8(FILL_INT)
    return out


def build_phase_map(records: Iterable[Mapping[str, Any]], config: Mapping[str, Any] | None = None) -> xr.Dataset:
    """Combine per-run result records into one Dataset on the sweep coordinates.

    Parameters
    ----------
    records : iterable of mapping
        Result records (``result.json``) of the runs.
    config : mapping, optional
        The workflow configuration, stored as a global attribute.

    Returns
    -------
    xarray.Dataset
        Dimensions :data:`DIMS`; points absent from the sweep are NaN (or the
        fill value -1 for integer flags).

    Raises
    ------
    ValueError
        If two records have the same coordinates.
    """
    rows = [record_row(r) for r in records]
    if not rows:
        raise ValueError("no run records to combine")
    table = pd.DataFrame(rows)
    duplicated = table.duplicated(list(DIMS))
    if duplicated.any():
        raise ValueError(f"two records share coordinates: {table.loc[duplicated, list(DIMS)].to_dict('records')[:3]}")
    versions = sorted(set(table.pop("lammps_version")))
    ds = dataset_from_table(table.set_index(list(DIMS)))
    for name in FLAGS:
        ds[name] = _flag_variable(ds[name].where(ds[name] >= 0), ["false", "true"], f"run {name}")
    ds["fitted"] = _flag_variable(ds["fitted"], ["false", "true"],
                                  "run enters the joint fits and the crossover (converged and jammed)")
    for name, (_, long_name) in {**TEXT_VARIABLES, "excluded_reason": (None, "why the run is left out of "
                                 "the joint fits and the crossover (empty: fitted)")}.items():
        ds[name] = ds[name].fillna("").astype(str)
        ds[name].attrs.update(long_name=long_name)
    ds["response"] = _flag_variable(ds["response"], list(RESPONSE_CODES), "classified response")
    ds["fit_covariance"] = _flag_variable(ds["fit_covariance"], list(COVARIANCE_CODES),
                                          "shell errors the fit used (diagonal: d_r_sem only)")
    ds["run_dir"] = ds["run_dir"].fillna("").astype(str)
    ds["run_dir"].attrs.update(long_name="directory of the run's files, as read (empty: no run)")
    _annotate(ds)
    ds.attrs.update(
        title="kappamap phase map: quasi-elastic versus anomalous response",
        kappamap_version=__version__,
        aggregation_digest=aggregation_digest(),
        lammps_version=", ".join(versions),
        units_system="LAMMPS units lj",
        conventions="CF-1.8",
        config=json.dumps(config or {}, sort_keys=True, default=str),
    )
    return ds


def ensemble_profile(profiles: list[Mapping[str, Any]], min_seeds_scatter: int = 3) -> dict[str, np.ndarray]:
    """Average per-seed shell profiles of one parameter point, shell by shell.

    Parameters
    ----------
    profiles : list of mapping
        Per-seed profiles with equal shell grids: ``r``, ``d_r``, ``d_r_sem``,
        ``count`` (arrays of shape (n_shells,)).
    min_seeds_scatter : int
        With at least this many seeds the standard error comes from the
        seed-to-seed scatter of the shell means; with fewer it is the pooled
        within-shell standard error.

    Returns
    -------
    dict
        ``r``, ``r_mean`` (count-weighted mean particle radius), ``r_std`` (pooled radial spread),
        ``d_r`` (count-weighted mean), ``d_r_sem``, ``count`` (summed),
        ``n_seeds`` and ``sem_method`` (``"seed scatter"`` or ``"pooled"``).
    """
    r = np.asarray(profiles[0]["r"], dtype=float)
    r_mean_all = np.array([p.get("r_mean", p["r"]) for p in profiles], dtype=float)
    r_std_all = np.array([p.get("r_std", np.zeros(len(r))) for p in profiles], dtype=float)
    for p in profiles[1:]:
        rp = np.asarray(p["r"], dtype=float)
        # seeds of one point share their grid exactly: the equality test spares allclose's cost
        if len(rp) != len(r) or not (np.array_equal(rp, r) or np.allclose(rp, r)):
            raise ValueError("profiles of one ensemble must share their shell grid")
    d = np.array([p["d_r"] for p in profiles], dtype=float)
    sem = np.array([p["d_r_sem"] for p in profiles], dtype=float)
    count = np.array([p["count"] for p in profiles], dtype=float)
    d_masked = np.where(count > 0, d, 0.0)
    total = count.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (count * d_masked).sum(axis=0) / total
        r_mean = (count * np.where(count > 0, r_mean_all, 0.0)).sum(axis=0) / total
        # pooled radial spread: within-seed variance plus the spread of the seed means
        r_var = np.where(count > 0, np.nan_to_num(r_std_all) ** 2 + (r_mean_all - r_mean) ** 2, 0.0)
        r_std = np.sqrt((count * r_var).sum(axis=0) / total)
        n_seeds = len(profiles)
        if n_seeds >= min_seeds_scatter:
            # the seed-to-seed scatter contains the disorder of the packings, which
            # the within-shell spread of one packing does not
            weights = count / total
            n_eff = 1.0 / np.sum(weights**2, axis=0)
            var = np.sum(weights * (d_masked - mean) ** 2, axis=0) * n_eff / (n_eff - 1.0)
            ensemble_sem = np.sqrt(var / n_eff)
            method = "seed scatter"
        else:
            ensemble_sem = np.sqrt(np.nansum((count * sem) ** 2, axis=0)) / total
            method = "pooled"
    return {"r": r, "r_mean": r_mean, "r_std": r_std, "d_r": mean, "d_r_sem": ensemble_sem, "count": total,
            "n_seeds": n_seeds, "sem_method": method}


ENSEMBLE_SHARED_AMPLITUDE = False
"""Default amplitude model of the joint ensemble fit: one amplitude per seed (see docs/fit.md)."""

ENSEMBLE_FIT_FIELDS: dict[str, tuple[str, str]] = {
    "kappa": ("1 / lj length", "sqrt(|kappa2|) of the joint fit of all seeds (the branch is the sign of kappa2)"),
    "kappa_lo": ("1 / lj length", "lower end of the 68 % interval of the joint sqrt(|kappa2|), 0 when the kappa2 "
                                  "interval contains 0 (see kappa_interval_method)"),
    "kappa_hi": ("1 / lj length", "upper end of the 68 % interval of the joint sqrt(|kappa2|) "
                                  "(see kappa_interval_method)"),
    "kappa_jackknife_err": ("1 / lj length", "jackknife standard error of the signed joint kappa over the "
                                             "leave-one-seed-out refits (anomalous and fast-decay calls; else NaN)"),
    "dilation_tau2": ("dimensionless", "between-seed variance of a homogeneous dilation strain, estimated from "
                                       "the seeds and added to every seed's covariance (NaN: under 3 seeds)"),
    "shell_scale_max": ("dimensionless", "largest factor by which the seeds' between-seed shell variance "
                                         "raised a stated shell variance (NaN: under 3 seeds)"),
    "kappa_heterogeneity_q": ("dimensionless", "likelihood ratio of one kappa2 for all seeds against one per seed "
                                               "(in units of the joint errors; NaN: one seed)"),
    "kappa_heterogeneity_p": ("dimensionless", "chi2 p-value of kappa_heterogeneity_q on n_seeds_used - 1 dof; "
                                               "a screening call needs p >= the fit's p_seeds_disagree"),
    "kappa_err": ("1 / lj length", "half-width of the smallest symmetric error bar holding [kappa_lo, kappa_hi]"),
    "kappa2": ("1 / lj length^2", "signed kappa squared of the joint fit (negative: modified Bessel branch)"),
    "kappa2_lo": ("1 / lj length^2", "lower end of the profile-likelihood interval of the joint kappa2"),
    "kappa2_hi": ("1 / lj length^2", "upper end of the profile-likelihood interval of the joint kappa2"),
    "delta_bic": ("dimensionless", "BIC(classical) - BIC(screened) of the joint fit"),
    "likelihood_ratio": ("dimensionless", "(chi2_classical - chi2_screened) / error_scale^2 of the joint fit"),
    "error_scale": ("dimensionless", "factor the stated errors of the joint fit were scaled up by"),
    "chi2_red_screened": ("dimensionless", "chi2 per degree of freedom of the joint screened fit"),
    "d0": ("lj length", "joint screened fit at the physical inner radius (seed-mean amplitude)"),
    "amplitude": ("dimensionless", "seed mean of the screened amplitudes of the joint fit"),
    "amplitude_classical": ("dimensionless", "seed mean of the classical amplitudes"),
    "n_shells": ("dimensionless", "shells used by the joint fit, summed over seeds"),
    "n_seeds_used": ("dimensionless", "seeds with enough usable shells, fitted jointly"),
    "r_min_fit": ("lj length", "smallest radius of a fitted shell"),
    "r_max_fit": ("lj length", "largest radius of a fitted shell"),
    "r_out_fit": ("lj length", "fitted r_out of the joint screened fit (analysis.radii floating; else NaN)"),
    "r_in_fit": ("lj length", "radius where the joint screened fit reaches the imposed displacement "
                              "(analysis.radii floating; else NaN)"),
}
"""FitResult fields stored in the summary (unit, long_name)."""


def _fraction_name(response: str) -> str:
    return response.replace("-", "_") + "_fraction"


def _covariance_from_run_dir(record: Mapping[str, Any]) -> np.ndarray | None:
    """``d_r_cov`` of the run's ``profile.nc`` when the record itself lacks it."""
    path = Path(str(record.get("run_dir", ""))) / "profile.nc"
    if not record.get("run_dir") or not path.is_file():
        return None
    with xr.open_dataset(path) as ds:
        return ds["d_r_cov"].to_numpy() if "d_r_cov" in ds else None


def seed_profiles(members: list[Mapping[str, Any]]) -> tuple[list[Any], list[str]]:
    """The fit inputs of a point's seeds (their record profiles) and notes on missing covariances."""
    inputs, notes = [], []
    for m in members:
        prof = dict(m["profile"])
        if "d_r_cov" not in prof:
            cov = _covariance_from_run_dir(m)
            if cov is not None:
                prof["d_r_cov"] = cov
        fit_input, note = profile_input(prof)
        inputs.append(fit_input)
        if note:
            notes.append(f"seed {_get(m, ('parameters', 'seed'))}: {note}")
    return inputs, notes


def imposed_displacement_of(record: Mapping[str, Any]) -> float:
    """Imposed displacement of a run's inflated sphere's surface [lj length]: ``r_in (1 - 1 / (1 + p / 100))``.

    ``r_in`` is the inflated radius of the record's profile, ``p`` the inflation in percent.
    """
    r_in = float(record["profile"]["r_in"])
    percent = float(record["inflation"]["inflation_percent"])
    return r_in * (1.0 - 1.0 / (1.0 + percent / 100.0))


def _seed_number(record: Mapping[str, Any], position: int) -> Any:
    """A record's seed number, or ``#position`` (its place in the point) when it has none."""
    seed = _get(record, ("parameters", "seed"))
    return seed if seed is not None else f"#{position}"


def fit_point(members: list[Mapping[str, Any]], fit_options: Mapping[str, Any] | None = None,
              shared_amplitude: bool = ENSEMBLE_SHARED_AMPLITUDE) -> dict[str, Any]:
    """Joint fit of all seeds of one parameter point (one kappa2, each seed its own errors).

    Returns
    -------
    dict
        :meth:`kappamap.fit.FitResult.to_dict` of the joint fit; ``notes``
        also names seeds without a covariance (diagonal errors used) and a
        spread of ``r_out`` or ``r_in`` between seeds.
    """
    if not members:  # every seed left out: an undetermined fit that says why
        fit = fit_joint([], float("nan"), float("nan"), shared_amplitude=shared_amplitude,
                        **(fit_options or {})).to_dict()
        fit["notes"] = "; ".join(filter(None, [fit["notes"], "no seed to fit"]))
        return fit
    inputs, notes = seed_profiles(members)
    r_out = np.array([float(m["profile"]["r_out"]) for m in members])
    r_in = np.array([float(m["profile"]["r_in"]) for m in members])
    for name, values in (("r_out", r_out), ("r_in", r_in)):
        if np.nanmax(values) - np.nanmin(values) > 1e-9 * np.nanmax(np.abs(values)):
            notes.append(f"seeds differ in {name} ({np.nanmin(values):.6g} to {np.nanmax(values):.6g} "
                         f"lj length); the seed mean is used")
    options = dict(fit_options or {})
    if options.get("radii") == "floating" and options.get("d_imposed") is None:
        options["d_imposed"] = float(np.nanmean([imposed_displacement_of(m) for m in members]))
    fit = fit_joint(inputs, float(np.nanmean(r_out)), float(np.nanmean(r_in)),
                    shared_amplitude=shared_amplitude,
                    seed_labels=[_seed_number(m, i) for i, m in enumerate(members)], **options).to_dict()
    fit["notes"] = "; ".join(filter(None, [fit["notes"], *notes]))
    return fit


CHUNKS_PER_WORKER = 8
"""Chunks of points each worker of :func:`fit_points` gets on average: few enough that handing
them over costs little, enough that a worker left with the last, slow chunk (a point called
anomalous refits every seed left out) does not keep the others waiting long."""


_FORKED_POINTS: dict[int, Sequence[list[Mapping[str, Any]]]] = {}
"""The points of each running :func:`fit_points` call, by call number: its forked workers
inherit them, so that a task is an index range instead of the records themselves
(pickling and unpickling the records of 10^4 runs cost more than 1 s)."""
_CALLS = itertools.count()


def _fit_range(call: int, start: int, stop: int, fit_options: Mapping[str, Any] | None,
               shared_amplitude: bool) -> list[dict[str, Any]]:
    """:func:`fit_point` of the points ``start`` to ``stop`` of a call, in order (one worker task)."""
    points = _FORKED_POINTS[call]
    return [fit_point(points[i], fit_options, shared_amplitude=shared_amplitude) for i in range(start, stop)]


def fit_points(points: Sequence[list[Mapping[str, Any]]], fit_options: Mapping[str, Any] | None = None,
               shared_amplitude: bool = ENSEMBLE_SHARED_AMPLITUDE, workers: int = 1) -> list[dict[str, Any]]:
    """:func:`fit_point` of every point, in order, in ``workers`` processes.

    The joint fits of different points are independent; with ``workers > 1`` they run in
    a pool of processes forked from this one (Linux), in chunks of consecutive points.  The
    workers inherit the records, so a task is only an index range, and a result comes back
    pickled.  The results are those of the serial loop, in the same order, bit for bit (the
    same code on the same numbers).  An exception in a worker cancels the chunks not yet
    started and is raised here, with its type and message (the worker's traceback is its
    ``__cause__``); a worker that dies raises
    ``concurrent.futures.process.BrokenProcessPool``.

    Parameters
    ----------
    points : sequence of list of mapping
        The fitted seeds' result records of each point (each list as for :func:`fit_point`).
    fit_options : mapping, optional
        Options of :func:`kappamap.fit.fit_joint`.
    shared_amplitude : bool
        Amplitude model of the joint fit.
    workers : int
        Processes to fit in; 1 fits in this process.

    Returns
    -------
    list of dict
        One :func:`fit_point` result per point, in the order of ``points``.
    """
    with fitting_points(points, fit_options, shared_amplitude=shared_amplitude, workers=workers) as results:
        return results()


@contextlib.contextmanager
def fitting_points(points: Sequence[list[Mapping[str, Any]]], fit_options: Mapping[str, Any] | None = None,
                   shared_amplitude: bool = ENSEMBLE_SHARED_AMPLITUDE,
                   workers: int = 1) -> Iterator[Callable[[], list[dict[str, Any]]]]:
    """:func:`fit_points` started in the workers while the block runs; call the yielded function for the fits.

    With ``workers > 1`` this process is free inside the block (for work that does not
    need the fits); the function waits for the workers and returns what
    :func:`fit_points` returns.  With one worker the function fits the points itself.
    Leaving the block early (an exception) cancels the chunks not yet started.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    if workers == 1 or len(points) < 2:
        yield lambda: [fit_point(members, fit_options, shared_amplitude=shared_amplitude) for members in points]
        return
    workers = min(workers, len(points))
    size = max(1, -(-len(points) // (workers * CHUNKS_PER_WORKER)))
    options = dict(fit_options or {})
    call = next(_CALLS)
    _FORKED_POINTS[call] = points  # before the pool forks its workers
    try:
        # fork, not spawn or forkserver: the workers inherit the points, and those methods
        # would re-run the main module in every worker, which a Snakemake script
        # (scripts/phase_map.py) is, without a __main__ guard
        context = multiprocessing.get_context("fork")
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = [pool.submit(_fit_range, call, i, min(i + size, len(points)), options, shared_amplitude)
                       for i in range(0, len(points), size)]

            def results() -> list[dict[str, Any]]:
                return [fit for future in futures for fit in future.result()]

            try:
                yield results
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    finally:
        del _FORKED_POINTS[call]


def _display_profile(profiles: list[Mapping[str, Any]], min_seeds_scatter: int) -> dict[str, Any]:
    """Seed-averaged profile for the figures (not fitted); NaN when the shell grids differ."""
    try:
        return ensemble_profile(profiles, min_seeds_scatter=min_seeds_scatter)
    except ValueError:
        n = len(profiles[0]["r"])
        nan = np.full(n, np.nan)
        return {"r": np.asarray(profiles[0]["r"], dtype=float), "r_mean": nan, "r_std": nan, "d_r": nan,
                "d_r_sem": nan,
                "count": nan, "n_seeds": len(profiles), "sem_method": "none (shell grids differ)"}


def build_summary(records: list[Mapping[str, Any]], fit_options: Mapping[str, Any] | None = None,
                  min_seeds_scatter: int = 3, shared_amplitude: bool = ENSEMBLE_SHARED_AMPLITUDE,
                  workers: int = 1) -> xr.Dataset:
    """Every parameter point: the joint fit of all its seeds, the class fractions, a display profile.

    Only the seeds without an :func:`exclusion_reason` (converged, jammed) are fitted and
    counted in the class fractions; the others are named in ``fit_notes``.

    Parameters
    ----------
    records : list of mapping
        Result records of the runs.
    fit_options : mapping, optional
        Options of :func:`kappamap.fit.fit_joint` (e.g. from :func:`fit_options`).
    min_seeds_scatter : int
        Seeds from which the *display* profile's error bars come from the seed
        scatter (see :func:`ensemble_profile`); the fit does not use them.
    shared_amplitude : bool
        Amplitude model of the joint fit.
    workers : int
        Processes the joint fits of the points run in (:func:`fit_points`); the
        summary is the same for any number.

    Returns
    -------
    xarray.Dataset
        Dimensions :data:`ENSEMBLE_DIMS` (and ``shell`` for the display
        profiles): the joint fit's ``kappa``, ``kappa_lo``, ``kappa_hi``,
        ``kappa_err``, ``kappa2``, ``delta_bic``, ``likelihood_ratio``,
        ``response`` (class) and the other :data:`ENSEMBLE_FIT_FIELDS`;
        ``fit_covariance``, ``fit_notes``; ``n_seeds``, ``n_seeds_excluded``; the
        fraction of the fitted seeds in each class (``quasi_elastic_fraction``,
        ``anomalous_fraction``, ``undetermined_fraction``, ``fast_decay_fraction``),
        ``converged_fraction``, ``jammed_fraction``; seed means of state variables; and
        ``ensemble_r``, ``ensemble_d_r``, ``ensemble_d_r_sem``, ``ensemble_count``.
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for record in records:
        c = _coordinates(record)
        groups.setdefault(tuple(c[k] for k in ENSEMBLE_DIMS), []).append(record)
    points = sorted(groups.items())
    # runs that did not converge or are not jammed stay in the phase map, flagged, and
    # are never fitted; state means and the display profile use the fitted seeds too
    fitted = [[m for m in all_members if not exclusion_reason(m)] for _, all_members in points]
    with fitting_points(fitted, fit_options, shared_amplitude=shared_amplitude, workers=workers) as fits_done:
        # what needs no joint fit is done while the workers fit (with one worker, before the fits)
        crossover = build_crossover(records)
        shown_of = [members or all_members for (_, all_members), members in zip(points, fitted)]
        displays = [_display_profile([m["profile"] for m in shown], min_seeds_scatter) for shown in shown_of]
        fits = fits_done()
    rows, shell_rows = [], []
    for (key, all_members), members, shown, ens, fit in zip(points, fitted, shown_of, displays, fits):
        excluded = [(m, exclusion_reason(m)) for m in all_members if exclusion_reason(m)]
        responses = [record_response(m) for m in members]
        left_out = (f"{len(excluded)} of {len(all_members)} seeds left out: "
                    + ", ".join(f"seed {_get(m, ('parameters', 'seed'))} ({why})" for m, why in excluded)
                    if excluded else "")
        row = dict(zip(ENSEMBLE_DIMS, key))
        row.update({name: fit[name] for name in ENSEMBLE_FIT_FIELDS})
        row.update(
            response=RESPONSE_CODES.get(fit["response"], RESPONSE_CODES["undetermined"]),
            fit_covariance=COVARIANCE_CODES.get(fit["covariance"], COVARIANCE_CODES["diagonal"]),
            fit_notes="; ".join(filter(None, [left_out, fit["reason"], fit["notes"], fit["cov_regularisation"]])),
            kappa_interval_method=fit["kappa_interval_method"],
            r_out=float(np.nanmean([float(m["profile"]["r_out"]) for m in shown])),
            n_seeds=len(all_members),
            n_seeds_excluded=len(excluded),
            **{_fraction_name(name): (responses.count(name) / len(members) if members else float("nan"))
               for name in RESPONSES},
            converged_fraction=float(np.mean([bool(m.get("converged")) for m in all_members])),
            jammed_fraction=float(np.mean([_get(m, ("pack", "jammed")) is not False for m in all_members])),
            pressure=_seed_mean(shown, ("pack", "pressure_wall")),
            pressure_over_k_n=float(np.mean([_pressure_over_k_n(m) for m in shown])),
            excess_contact_number=_seed_mean(shown, ("pack", "excess_contact_number")),
            contact_number=_seed_mean(shown, ("pack", "contact_number")),
            contacts_changed=_seed_mean(shown, ("inflation", "contacts_changed")),
            **dict(zip(("contacts_changed_fraction_min", "contacts_changed_fraction_max"),
                       _seed_extremes(shown, ("inflation", "contacts_changed_fraction")))),
            contact_damping_ratio_typical=_seed_mean(shown, ("derived", "contact_damping_ratio_typical")),
            nonaffine_fraction=_seed_mean(shown, ("plasticity", "nonaffine_fraction_median")),
            sem_method=ens["sem_method"],
        )
        rows.append(row)
        for i in range(len(ens["r"])):
            shell_rows.append({**dict(zip(ENSEMBLE_DIMS, key)), "shell": i, "ensemble_r": ens["r"][i],
                               "ensemble_r_mean": ens["r_mean"][i], "ensemble_r_std": ens["r_std"][i],
                               "ensemble_d_r": ens["d_r"][i], "ensemble_d_r_sem": ens["d_r_sem"][i],
                               "ensemble_count": ens["count"][i]})
    table = pd.DataFrame(rows).set_index(list(ENSEMBLE_DIMS))
    methods = sorted(set(table.pop("sem_method")))
    ds = dataset_from_table(table)
    shells = dataset_from_table(pd.DataFrame(shell_rows).set_index([*ENSEMBLE_DIMS, "shell"]))
    ds = xr.merge([ds, shells])
    ds["response"] = _flag_variable(ds["response"], list(RESPONSE_CODES),
                                    "classified response of the joint fit of all seeds")
    ds["fit_covariance"] = _flag_variable(ds["fit_covariance"], list(COVARIANCE_CODES),
                                          "shell errors of the joint fit (diagonal: d_r_sem only)")
    ds["fit_notes"] = ds["fit_notes"].fillna("").astype(str)
    ds["fit_notes"].attrs.update(long_name="why the joint fit is undetermined, fallbacks taken, regularisation")
    ds["kappa_interval_method"] = ds["kappa_interval_method"].fillna("").astype(str)
    ds["kappa_interval_method"].attrs.update(
        long_name="how kappa_lo and kappa_hi were made: profile likelihood, or jackknife over seeds")
    attrs = {name: ua for name, ua in ENSEMBLE_FIT_FIELDS.items()}
    attrs.update({_fraction_name(name): ("dimensionless", f"fraction of the fitted seeds classified {name}")
                  for name in RESPONSES})
    attrs.update({
        "r_out": ("lj length", "wall radius (seed mean)"),
        "n_seeds": ("dimensionless", "seeds of the point"),
        "n_seeds_excluded": ("dimensionless", "seeds left out of the joint fit and the class fractions "
                                              "(not converged or not jammed; see fit_notes)"),
        "converged_fraction": ("dimensionless", "fraction of seeds whose relaxations converged"),
        "jammed_fraction": ("dimensionless", "fraction of seeds whose packing is jammed"),
        "pressure": ("lj pressure", "seed mean of the wall pressure before inflation"),
        "pressure_over_k_n": ("dimensionless", "seed mean of the wall pressure over k_n before inflation"),
        "excess_contact_number": ("dimensionless", "seed mean of Z - 6, Z without rattlers (packing)"),
        "contact_number": ("dimensionless", "seed mean of the contact number (no rattlers)"),
        "contacts_changed": ("dimensionless", "seed mean of contacts broken plus made"),
        "contacts_changed_fraction_min": ("dimensionless", "smallest fraction of contacts broken or made by "
                                                           "the inflation over the seeds"),
        "contacts_changed_fraction_max": ("dimensionless", "largest fraction of contacts broken or made by "
                                                           "the inflation over the seeds (a large max/min: "
                                                           "seeds that rearranged and seeds that did not)"),
        "contact_damping_ratio_typical": ("dimensionless", "seed mean of the contact damping ratio at the mean "
                                                           "delta R_eff"),
        "nonaffine_fraction": ("dimensionless", "seed mean of the median non-affine fraction"),
        "ensemble_r": ("lj length", "shell centre"),
        "ensemble_r_mean": ("lj length", "count-weighted mean particle radius in the shell"),
        "ensemble_r_std": ("lj length", "radial spread of the particles in the shell, pooled over seeds"),
        "ensemble_d_r": ("lj length", "count-weighted seed mean of the radial displacement (display only)"),
        "ensemble_d_r_sem": ("lj length", "standard error of ensemble_d_r (display only)"),
        "ensemble_count": ("dimensionless", "particles in the shell, summed over seeds"),
    })
    for name, (units, long_name) in attrs.items():
        ds[name].attrs.update(units=units, long_name=long_name)
    ds = label_coordinates(xr.merge([ds, crossover], join="outer", compat="no_conflicts"))
    ds.attrs.update(
        title="kappamap seed ensembles: joint fit of all seeds of every point, class fractions",
        kappamap_version=__version__, aggregation_digest=aggregation_digest(),
        units_system="LAMMPS units lj", conventions="CF-1.8",
        fit_radii=str((fit_options or {}).get("radii", "physical")),
        ensemble_fit=("joint fit of all seeds: one kappa2, each seed its own shell covariance and "
                      + ("one shared amplitude" if shared_amplitude else "its own amplitude")),
        ensemble_sem_method=", ".join(methods),
        ensemble_sem_note=(f"display profile ensemble_d_r: error bars from the seed-to-seed scatter of the shell "
                           f"means with at least {min_seeds_scatter} seeds, else the pooled within-shell standard "
                           f"error; the joint fit does not use them"),
    )
    return ds


def _pressure_over_k_n(record: Mapping[str, Any]) -> float:
    """P/k_n of a run's packing (records made before it was stored: wall pressure / k_n)."""
    value = _get(record, ("pack", "pressure_over_k_n"))
    if value is None or not np.isfinite(value):
        value = record["pack"]["pressure_wall"] / record["parameters"]["k_n"]
    return float(value)


def build_crossover(records: list[Mapping[str, Any]], level: float = 0.68, n_boot: int = 1000) -> xr.Dataset:
    """The crossover pressure P*/k_n of every curve (fixed N, k_n, drag ratio, inflation).

    Each run counts as anomalous or not by its own classification; the curve runs
    over the packing fractions, which set P/k_n (see :mod:`kappamap.crossover`).  Runs
    with an :func:`exclusion_reason` are left out.

    Returns
    -------
    xarray.Dataset
        Dimensions :data:`kappamap.crossover.CURVE_DIMS`; ``p_star``,
        ``p_star_lo``, ``p_star_hi`` (bootstrap interval at ``level``), the
        slope, the counts, and ``p_star_reason`` (why a value is NaN or open).
    """
    pressure, anomalous, curve, point = [], [], [], []
    every_curve = set()
    for record in records:
        c = _coordinates(record)
        every_curve.add(tuple(c[k] for k in CURVE_DIMS))
        if exclusion_reason(record):  # never fitted: not converged or not jammed
            continue
        pressure.append(_pressure_over_k_n(record))
        anomalous.append(_get(record, ("fit", "response")) == "anomalous")
        curve.append(tuple(c[k] for k in CURVE_DIMS))
        point.append(tuple(c[k] for k in ENSEMBLE_DIMS))
    rows = []
    for key, result in crossover_table(pressure, anomalous, curve, point, level=level, n_boot=n_boot):
        rows.append({**dict(zip(CURVE_DIMS, key)), "p_star": result.p_star, "p_star_lo": result.p_star_lo,
                     "p_star_hi": result.p_star_hi, "p_star_slope": result.slope,
                     "p_star_runs": result.n_runs, "p_star_points": result.n_points,
                     "p_star_outside_fraction": result.outside_fraction, "p_star_reason": result.reason})
    # a curve none of whose runs is fitted keeps its place, with NaN and the reason (the summary's
    # variables do not depend on which runs converged)
    for key in sorted(every_curve - {tuple(row[k] for k in CURVE_DIMS) for row in rows}):
        rows.append({**dict(zip(CURVE_DIMS, key)), "p_star": math.nan, "p_star_lo": math.nan,
                     "p_star_hi": math.nan, "p_star_slope": math.nan, "p_star_runs": 0, "p_star_points": 0,
                     "p_star_outside_fraction": math.nan,
                     "p_star_reason": "no run of the curve is fitted (every one left out: not converged or not jammed)"})
    if not rows:  # no records
        return xr.Dataset()
    ds = dataset_from_table(pd.DataFrame(rows).set_index(list(CURVE_DIMS)))
    for name, (units, long_name) in CROSSOVER_ATTRS.items():
        ds[name].attrs.update(units=units, long_name=long_name)
    for name in ("p_star_lo", "p_star_hi"):
        ds[name].attrs["confidence_level"] = level
    ds["p_star_reason"] = ds["p_star_reason"].fillna("").astype(str)
    ds["p_star_reason"].attrs.update(long_name="why P*/k_n is NaN or its interval open")
    return ds


@contextlib.contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector inside the block (and leave it as it was found).

    Records parsed from JSON hold no reference cycles, but every few thousand new
    containers the collector rescans everything still alive: aggregating 10^4 records
    spent 0.6-0.7 s (of about 10 s) in it, all for nothing collected.  Reference
    counting still frees everything as usual; only cycles wait for the end of the
    block (peak memory measured unchanged, about 500 MiB for 10^4 records).
    """
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


def read_records(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Read result records (JSON) from ``paths``, each with ``run_dir``, the directory it was read from.

    The lists of numbers of each record's ``profile`` (``r``, ``d_r``, ``d_r_sem``,
    ``count``, ``d_r_cov``, ...) become float arrays of shape (n_shells,) or
    (n_shells, n_shells), ``null`` NaN.  The cyclic garbage collector is paused while
    parsing (:func:`cyclic_gc_paused`).
    """
    records = []
    with cyclic_gc_paused():
        for path in paths:
            path = os.fspath(path)  # plain strings: pathlib's parsing cost a quarter of the reading
            with open(path, "rb") as f:  # bytes: JSON is UTF-8, no text-layer decoding
                record = json.loads(f.read())
            record.setdefault("run_dir", os.path.dirname(path) or ".")  # where its files are, for the report
            _profile_arrays(record)
            records.append(record)
    return records


def _profile_arrays(record: dict[str, Any]) -> None:
    """The record's per-shell profile lists as float arrays, in place (``null`` becomes NaN).

    A list of Python floats costs about four times the memory of an array, and a forked
    worker that reads it writes to every page it touches (reference counts), so the
    records of 10^4 runs would be copied into every worker of :func:`fit_points`.
    """
    profile = record.get("profile")
    if not isinstance(profile, dict):
        return
    for name, value in profile.items():
        if isinstance(value, list):
            try:
                array = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                continue  # not numbers: left as read, for the checks downstream to name
            if array.ndim in (1, 2):
                profile[name] = array


def write_netcdf(ds: xr.Dataset, path: str | Path) -> None:
    """Write ``ds`` to netCDF atomically (a temporary file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    ds.to_netcdf(tmp)
    tmp.replace(path)


def write_partial(result_paths: list[str | Path], missing: Mapping[str, str], out_dir: str | Path,
                  config: Mapping[str, Any] | None = None) -> list[Path]:
    """Phase map and summary of the finished runs only, after a failed sweep.

    Parameters
    ----------
    result_paths : list of path
        ``result.json`` of the finished runs; those analysed by other analysis code
        (:func:`stale_analyses`) are left out and named in the attribute ``stale_analyses``.
    missing : mapping of str to str
        Run id to the directory holding its logs, for every run that is missing.
    out_dir : path
        Where ``phase_map.partial.nc`` and ``phase_map_summary.partial.nc`` go.

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    records = read_records(result_paths)
    # records of other analysis code stay out of the map (one analysis per map), named in it
    stale = dict(stale_analyses(records, analysis_digest()))
    records = [r for r in records if str(r.get("run_dir")) not in stale]
    note = {"incomplete": "true", "missing_runs": json.dumps(dict(missing), sort_keys=True),
            "stale_analyses": json.dumps(stale, sort_keys=True)}
    phase_map = build_phase_map(records, config=config)
    phase_map.attrs.update(note)
    summary = build_summary(records, fit_options=fit_options((config or {}).get("analysis")))
    summary.attrs.update(note)
    paths = [out_dir / "phase_map.partial.nc", out_dir / "phase_map_summary.partial.nc"]
    write_netcdf(phase_map, paths[0])
    write_netcdf(summary, paths[1])
    return paths
