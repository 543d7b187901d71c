"""Join two seed-ensemble summaries (``phase_map_summary.nc``) by their coordinates.

A study whose runs were made at different times (say, more seeds at one size, whose other
sizes' runs are no longer on disk) is mapped from the runs that exist, and its summary is
then joined to the committed one: every point (``n_atoms, k_n, phi, drag_ratio, inflation``)
with seeds in NEW comes from NEW, every other point from BASE. A point in both is refused
unless ``--replace`` is given. The per-curve crossover variables (``p_star*``, which combine
the phi of a curve) are taken from the summary that holds all of a curve's points and are
left empty, with a reason, where a curve mixes both. The two summaries must come from the
same kind of fit (``fit_radii``, ``ensemble_fit``); their aggregation digests are recorded in
the output's attributes (``joined_from``).

Run:

    python validation/join_summaries.py BASE.nc NEW.nc --out OUT.nc [--replace]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from kappamap.phasemap import ENSEMBLE_DIMS as POINT_DIMS, write_netcdf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, git_commit, shown_path  # noqa: E402

#: attributes that say what kind of fit made a summary: two summaries that differ in one are not joined
SAME_FIT = ("fit_radii", "ensemble_fit", "units_system")


class JoinError(ValueError):
    """The two summaries cannot be joined (a different fit, or a point in both without ``replace``)."""


def _has_point(summary: xr.Dataset) -> xr.DataArray:
    return summary["n_seeds"].fillna(0) > 0


def _fill_strings(da: xr.DataArray) -> xr.DataArray:
    if da.dtype.kind in "OUS":
        values = np.where(da.isnull().values, "", da.values).astype(str)
        return da.copy(data=values)
    return da


def join_summaries(base: xr.Dataset, new: xr.Dataset, replace: bool = False) -> xr.Dataset:
    """The points of ``new`` joined to those of ``base``, by coordinates.

    Parameters
    ----------
    base, new : xarray.Dataset
        Seed-ensemble summaries (as ``kappamap.phasemap.build_summary`` writes them); a point
        is one with ``n_seeds > 0``.
    replace : bool
        Take a point that both hold from ``new``; without it such a point is a :class:`JoinError`.

    Returns
    -------
    xarray.Dataset
        On the union of both coordinates; ``base``'s variable and global attributes, with
        ``joined_from`` (JSON: which points came from which summary, their digests).
    """
    for key in SAME_FIT:
        if base.attrs.get(key) != new.attrs.get(key):
            raise JoinError(f"the summaries differ in {key!r}: {base.attrs.get(key)!r} against "
                            f"{new.attrs.get(key)!r}")
    base_a, new_a = xr.align(base, new, join="outer")
    in_new, in_base = _has_point(new_a), _has_point(base_a)
    both = in_new & in_base
    if bool(both.any()) and not replace:
        first = both.where(both, drop=True).to_dataframe(name="both").index[0]
        raise JoinError(f"{int(both.sum())} point(s) are in both summaries (first: "
                        f"{dict(zip(POINT_DIMS, (np.asarray(v).item() for v in first)))}); pass replace=True (--replace) to take them "
                        "from the new one")
    out = xr.Dataset(coords=base_a.coords, attrs=dict(base.attrs))
    curve_dims = tuple(d for d in POINT_DIMS if d != "phi")
    # a curve (all phi of one n_atoms, k_n, drag_ratio, inflation) comes from one summary or is mixed
    curve_new = in_new.any("phi")
    curve_base_kept = (in_base & ~in_new).any("phi")
    mixed = curve_new & curve_base_kept
    for name in base.data_vars:
        if name not in new.data_vars:
            raise JoinError(f"variable {name!r} of the base summary is missing from the new one")
        b, n = base_a[name], new_a[name]
        if "phi" in b.dims:
            joined = xr.where(in_new, n, b)
        elif set(curve_dims) <= set(b.dims):
            joined = xr.where(curve_new, n, b)
            if name == "p_star_reason":
                joined = xr.where(mixed, "not recomputed: the curve's points come from two summaries", joined)
            elif joined.dtype.kind == "f":
                joined = joined.where(~mixed)
        else:
            raise JoinError(f"variable {name!r} has neither the point nor the curve dimensions: {b.dims}")
        joined = _fill_strings(joined.transpose(*b.dims))
        if b.dtype.kind in "iu" and not bool(joined.isnull().any()):
            joined = joined.astype(b.dtype)
        out[name] = joined.assign_attrs(base[name].attrs)
    for name in out.coords:
        out[name].attrs = dict(base[name].attrs)
    def points(mask: xr.DataArray) -> list[dict[str, float]]:
        return [dict(zip(POINT_DIMS, (np.asarray(v).item() for v in idx)))
                for idx in mask.where(mask, drop=True).to_dataframe(name="m").dropna().index]

    out.attrs["joined_from"] = json.dumps({
        "base_aggregation_digest": base.attrs.get("aggregation_digest", ""),
        "new_aggregation_digest": new.attrs.get("aggregation_digest", ""),
        "points_from_new": points(in_new), "points_replaced": points(both),
        "curves_mixed": int(mixed.sum())})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("base", type=Path, help="phase_map_summary.nc whose points are kept unless NEW has them")
    ap.add_argument("new", type=Path, help="phase_map_summary.nc whose points are taken")
    ap.add_argument("--out", type=Path, required=True, help="the joined summary (netCDF)")
    ap.add_argument("--replace", action="store_true", help="take points that both hold from NEW")
    args = ap.parse_args(argv)
    with xr.open_dataset(args.base) as base, xr.open_dataset(args.new) as new:
        try:
            joined = join_summaries(base.load(), new.load(), replace=args.replace)
        except JoinError as err:
            print(f"join_summaries: {err}", file=sys.stderr)
            return 2
    joined.attrs["joined_by"] = f"{command_line(__file__, argv)} (commit {git_commit()})"
    joined.attrs["joined_base"], joined.attrs["joined_new"] = shown_path(args.base), shown_path(args.new)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_netcdf(joined, args.out)
    info = json.loads(joined.attrs["joined_from"])
    print(f"{len(info['points_from_new'])} point(s) from {args.new} ({len(info['points_replaced'])} replaced), "
          f"the rest from {args.base}: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
