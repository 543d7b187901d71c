"""One run's analysis: displacement profile, both fits, figure, and the merged result record."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .codedigest import analysis_digest
from .dump import read_dump
from .fit import fit_dataset
from .plasticity import non_affine, non_affine_summary
from .plots import plot_run
from .profile import DEFAULT_WALL_EXCLUSION, profile_dataset, write_profile
from .sweep import PACK_KEYS

PROFILE_VARIABLES = ("r", "r_mean", "r_std", "d_r", "d_r_sem", "d_r_sem_independent", "count", "d_r_cov")
"""Profile arrays copied into the result record (the phase map needs nothing else)."""


def parameter_label(n_atoms: int, k_n: float, phi: float, inflation: float, drag_ratio: float, seed: int,
                    converged: bool) -> str:
    """A run's parameters with their units, e.g. for a figure title (inflation in percent)."""
    return (f"N = {int(n_atoms)}, k_n = {k_n:g} lj pressure, phi = {phi:g}, "
            f"inflation {inflation:g} %, drag ratio {drag_ratio:g}, seed {int(seed)}"
            + ("" if converged else "  [NOT CONVERGED]"))


def run_title(record: dict[str, Any]) -> str:
    """Figure title with the run's parameters and their units."""
    p = record["parameters"]
    return parameter_label(p["n_atoms"], p["k_n"], p["phi"], record["inflation"]["inflation_percent"],
                           p["drag_ratio"], p["seed"], bool(record.get("converged")))


def analyse_run(record: dict[str, Any], before: str | Path, after: str | Path, profile_path: str | Path,
                figure_path: str | Path, shell_width: float = 1.0, min_count: int = 10,
                r_min: float | None = None, r_max: float | None = None,
                d2min_cutoff: float = 2.0, centre_id: int = 1,
                wall_exclusion: float = DEFAULT_WALL_EXCLUSION, radii: str = "physical") -> dict[str, Any]:
    """Profile and fit one run; write its profile (netCDF) and figure; return the result record.

    Parameters
    ----------
    record : dict
        The run record of the simulation stage (``run.json``).
    before, after : path
        Full-precision dumps of the relaxed state before and after inflation.
    profile_path, figure_path : path
        Outputs: the profile netCDF and the figure (PNG).
    shell_width : float
        Shell width [lj length].
    min_count, r_min, r_max
        Fit options (see :func:`kappamap.fit.fit_profile`); r in lj length.
    d2min_cutoff : float
        Neighbour cutoff of D2min [lj length] (see :mod:`kappamap.plasticity`).
    centre_id : int
        Atom id of the inflated centre sphere.
    wall_exclusion : float
        Particles within this distance of the wall are left out of the profile
        [lj length] (see :func:`kappamap.profile.profile_dataset`).
    radii : {"physical", "floating"}
        Fit mode of the radii (see :mod:`kappamap.fit.floating`).

    Returns
    -------
    dict
        ``record`` plus ``fit`` (the fit result), ``profile`` (its arrays,
        ``r_out``, ``r_in``, ``shell_width``) and ``plasticity`` (D2min summaries).
    """
    r_out = float(record["derived"]["r_out"])
    before_dump, after_dump = read_dump(before), read_dump(after)
    ds = profile_dataset(before_dump, after_dump, shell_width=shell_width, r_out=r_out, centre_id=centre_id,
                         wall_exclusion=wall_exclusion)
    for name in PACK_KEYS:
        ds.attrs[name] = record["parameters"][name]
    ds.attrs["inflation"] = record["inflation"]["inflation_percent"]
    ds.attrs["converged"] = int(bool(record.get("converged")))
    ds.attrs["lammps_version"] = record.get("lammps_version", "unknown")
    ds.attrs["templates_digest"] = record["inflation"].get("templates_digest", "unknown")
    ds.attrs["analysis_digest"] = analysis_digest()  # the code that made this file
    write_profile(ds, profile_path)
    fit = fit_dataset(ds, min_count=min_count, r_min=r_min, r_max=r_max, radii=radii)
    figure = plot_run(ds, fit, title=run_title(record))
    figure.savefig(figure_path, dpi=110)
    result = dict(record)
    result["analysis_digest"] = analysis_digest()
    result["fit"] = fit.to_dict()
    result["fit"]["options"] = {"shell_width": shell_width, "min_count": min_count,
                                "r_min": r_min, "r_max": r_max, "wall_exclusion": wall_exclusion,
                                "radii": radii}
    result["profile"] = {name: np.asarray(ds[name].values, dtype=float).tolist()
                         for name in PROFILE_VARIABLES if name in ds.variables}
    result["profile"].update(r_out=r_out, r_in=float(ds.attrs["r_in"]), shell_width=float(shell_width),
                             wall_exclusion=float(wall_exclusion), error_model=ds.attrs["error_model"])
    # which snapshot of each dump was read (the last one of a multi-frame file)
    result["profile"]["frames"] = {side: {"frame": ds.attrs[f"{side}_frame"], "n_frames": ds.attrs[f"{side}_n_frames"],
                                          "timestep": ds.attrs[f"{side}_timestep"]} for side in ("before", "after")}
    # the dumps are sorted by id (checked by profile_dataset), so rows match
    nonaffine = non_affine(before_dump.positions, after_dump.positions, d2min_cutoff)
    result["plasticity"] = {"d2min_cutoff": float(d2min_cutoff),
                            **non_affine_summary(nonaffine, exclude=before_dump.ids == centre_id)}
    return result
