"""Console script ``kappamap``.

Each subcommand is one ``_register_<name>(subparsers)`` function that adds its
parser and sets ``func``; add a new one to ``SUBCOMMANDS``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kappamap.files import InputError, check_input_file, check_output_file, json_safe

__all__ = ["main", "build_parser", "SUBCOMMANDS", "json_safe"]

#: Units of the FitResult fields printed by ``kappamap fit``.
FIT_UNITS: dict[str, str] = {
    "kappa2": "1/lj length^2", "kappa2_err": "1/lj length^2", "kappa2_lo": "1/lj length^2",
    "kappa2_hi": "1/lj length^2", "kappa2_search_min": "1/lj length^2",
    "kappa2_search_max": "1/lj length^2",
    "kappa": "1/lj length", "kappa_err": "1/lj length", "kappa_lo": "1/lj length",
    "kappa_hi": "1/lj length", "kappa_jackknife_err": "1/lj length",
    "d0": "lj length", "d0_err": "lj length", "d0_classical": "lj length",
    "d0_classical_err": "lj length", "r_min_fit": "lj length", "r_max_fit": "lj length",
    "r_in": "lj length", "r_out": "lj length",
    "r_out_fit": "lj length", "r_out_fit_lo": "lj length", "r_out_fit_hi": "lj length",
    "r_out_fit_classical": "lj length", "r_out_fit_min": "lj length", "r_out_fit_max": "lj length",
    "r_in_fit": "lj length", "r_in_fit_classical": "lj length", "d_imposed": "lj length",
}


def _register_profile(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("profile", help="shell-averaged radial displacement profile -> netCDF",
                       description="Match BEFORE and AFTER dumps by atom id and write the "
                                   "shell-averaged radial displacement profile (netCDF). "
                                   "A dump with several frames (a trajectory) is read at its LAST "
                                   "frame; the profile records which frame and timestep were read "
                                   "(attributes before_frame, after_frame, *_timestep).")
    p.add_argument("before", help="dump before inflation")
    p.add_argument("after", help="dump after inflation and relaxation")
    p.add_argument("--out", required=True, help="output profile .nc")
    p.add_argument("--shell-width", type=float, default=None,
                   help="shell width [lj length] (default 1.0)")
    p.add_argument("--r-out", type=float, default=None,
                   help="wall radius [lj length] (default: estimated from the before dump); "
                        "refused if it leaves particles outside the shells")
    p.add_argument("--centre-id", type=int, default=None,
                   help="atom id of the inflated sphere (default: the one sphere whose radius "
                        "changed between the dumps)")
    p.add_argument("--slab-half-width", type=float, default=None,
                   help="half thickness of the stored z = 0 slab [lj length] (default 0.5)")
    p.set_defaults(func=_cmd_profile)


def _cmd_profile(args: argparse.Namespace) -> int:
    from kappamap.dump import read_dump
    from kappamap.profile import (DEFAULT_SHELL_WIDTH, DEFAULT_SLAB_HALF_WIDTH, profile_dataset,
                                  write_profile)

    from kappamap.files import check_text_file

    for path, what in ((args.before, "before dump"), (args.after, "after dump")):
        check_text_file(path, what)
    check_output_file(args.out, [args.before, args.after])
    ds = profile_dataset(
        read_dump(args.before), read_dump(args.after),
        shell_width=args.shell_width if args.shell_width is not None else DEFAULT_SHELL_WIDTH,
        r_out=args.r_out, centre_id=args.centre_id,
        slab_half_width=(args.slab_half_width if args.slab_half_width is not None
                         else DEFAULT_SLAB_HALF_WIDTH),
    )
    write_profile(ds, args.out)
    return 0


def _register_fit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit classical and screened models to a profile",
                       description="Fit both models to a profile .nc and classify the response.")
    p.add_argument("profile", help="profile .nc written by 'kappamap profile'")
    p.add_argument("--json", action="store_true", help="print one JSON object (NaN -> null)")
    p.add_argument("--out", default=None, help="also write the JSON object to this file")
    p.add_argument("--min-count", type=int, default=None,
                   help="smallest particle count of a usable shell (default "
                        "kappamap.fit.DEFAULT_MIN_COUNT = 10)")
    p.add_argument("--r-min", type=float, default=None,
                   help="inner end of the fitted range [lj length] (default r_in)")
    p.add_argument("--r-max", type=float, default=None,
                   help="outer end of the fitted range [lj length] (default r_out)")
    p.add_argument("--kappa-max", type=float, default=None,
                   help="search |kappa| <= this [1/lj length] (default pi / (2 shell spacing))")
    p.add_argument("--no-inflate", action="store_true",
                   help="do not scale errors by sqrt(chi2/dof) when it exceeds 1")
    p.add_argument("--radii", choices=("physical", "floating"), default="physical",
                   help="physical (default): the models vanish at the wall radius; floating: r_out is "
                        "fitted too (0.9-1.1 x the wall radius) and r_in_fit is where the fit reaches "
                        "the imposed displacement r_in - r_in_before (docs/fit.md)")
    p.set_defaults(func=_cmd_fit)


def _format_table(d: dict[str, Any]) -> str:
    lines = []
    width = max(len(k) for k in d)
    for k, v in d.items():
        if k == "r_used":
            continue
        if isinstance(v, float):
            val = f"{v:.6g}"
        else:
            val = str(v)
        if isinstance(v, (bool, str)):
            unit = ""
        else:
            unit = FIT_UNITS.get(k, "dimensionless")
        lines.append(f"{k:<{width}}  {val:>14}  {unit}".rstrip())
    return "\n".join(lines)


def _cmd_fit(args: argparse.Namespace) -> int:
    from kappamap.fit import DEFAULT_MIN_COUNT, fit_dataset
    from kappamap.profile import read_profile

    check_input_file(args.profile, "profile")
    if args.out:
        check_output_file(args.out, [args.profile])
    try:
        ds = read_profile(args.profile)
    except (OSError, ValueError) as exc:
        raise InputError(f"{args.profile}: not a kappamap profile netCDF file ({exc})") from None
    if "d_r" not in ds or "r" not in ds.coords:
        raise InputError(f"{args.profile}: not a kappamap profile (no 'd_r' on coordinate 'r')")
    min_count = DEFAULT_MIN_COUNT if args.min_count is None else args.min_count
    opts: dict[str, Any] = {"min_count": min_count, "r_min": args.r_min,
                            "r_max": args.r_max, "inflate_errors": not args.no_inflate,
                            "radii": args.radii}
    if args.kappa_max is not None:
        opts["kappa2_bounds"] = (-args.kappa_max**2, args.kappa_max**2)
    res = fit_dataset(ds, **opts)
    d = res.to_dict()
    text = json.dumps(json_safe(d), allow_nan=False)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    if args.json:
        print(text)
    else:
        print(_format_table(d))
    return 0


#: Subcommand registrars, in help order.


def _register_runs(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "runs",
        help="list the runs of a configuration (their result paths), e.g. to target one point",
        description="Print one line per run of the sweep: the path of one of its files "
                    "under results/runs/protocol~ID/..., as the workflow names it. The "
                    "configuration is read like Snakemake reads it: config/config.yaml of the "
                    "working directory (or of --directory), merged with --configfile, validated "
                    "against the workflow's schema.",
    )
    p.add_argument("--configfile", nargs="*", default=[], help="config files merged over config/config.yaml")
    p.add_argument("-d", "--directory", default=".",
                   help="the workflow's working directory (default: the current directory)")
    p.add_argument("--match", action="append", default=[],
                   help="only runs whose id contains this text (repeatable; all must match)")
    p.add_argument("--file", default="result.json", help="file of the run to print (default result.json)")
    p.set_defaults(func=_cmd_runs)


def _cmd_runs(args: argparse.Namespace) -> int:
    from kappamap.config import load_config
    from kappamap.sweep import protocol_id, read_extra_points, run_table

    workdir = Path(args.directory)
    config = load_config(args.configfile, base=workdir / "config" / "config.yaml")
    extra = config.get("extra_points")
    runs = run_table(config["sweep"], read_extra_points(workdir / extra if extra else None))
    root = f"results/runs/protocol~{protocol_id(config['simulation'])}"
    for run_id in runs.index:
        if all(m in run_id for m in args.match):
            print(f"{root}/{run_id}/{args.file}")
    return 0


def _register_size_scaling(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "size-scaling",
        help="kappa and delta_bic of the joint seed fits against N, and kappa_inf -> size_scaling.nc",
        description="Read a seed-ensemble summary (phase_map_summary.nc) with at least 3 sizes n_atoms "
                    "on a curve (fixed k_n, phi, drag ratio, inflation); fit kappa = kappa_inf + c / r_out "
                    "and delta_bic = a + b ln N on every curve; write size_scaling.nc (units in attrs) "
                    "and, with --figure, its figure (PNG and PDF). See docs/size-scaling.md.",
    )
    p.add_argument("summary", help="phase_map_summary.nc of a sweep over n_atoms")
    p.add_argument("--out", required=True, help="output netCDF (size_scaling.nc)")
    p.add_argument("--figure", default=None, help="figure path without suffix (writes .png and .pdf)")
    p.add_argument("--level", type=float, default=0.68, help="confidence level of the intervals (default 0.68)")
    p.add_argument("--curves", choices=("fixed-phi", "fixed-pressure"), default="fixed-phi",
                   help="what a size curve holds fixed: phi (default), or the distance from jamming "
                        "(phi changes with N; exactly one phi with a fit per size and curve)")
    p.set_defaults(func=_cmd_size_scaling)


def _cmd_size_scaling(args: argparse.Namespace) -> int:
    import xarray as xr

    from kappamap.phasemap import write_netcdf
    from kappamap.sizescaling import curve_label, fitted_curves, plot_size_scaling, size_scaling

    check_input_file(args.summary, "summary")
    check_output_file(args.out, [args.summary])
    if not 0 < args.level < 1:
        raise InputError(f"--level {args.level}: must be in (0, 1)")
    try:
        with xr.open_dataset(args.summary) as summary:
            ds = size_scaling(summary.load(), level=args.level, curves=args.curves)
    except ValueError as exc:
        raise InputError(f"{args.summary}: {exc}") from None
    write_netcdf(ds, args.out)
    if args.figure:
        plot_size_scaling(ds, args.figure)
    for coords in fitted_curves(ds):
        c = ds.sel(coords)
        print(f"{curve_label(coords)}: kappa_inf = {float(c.kappa_inf):.3g} "
              f"[{float(c.kappa_inf_lo):.3g}, {float(c.kappa_inf_hi):.3g}] 1/lj length, "
              f"d(delta_bic)/d(ln N) = {float(c.delta_bic_slope):.3g} +- {float(c.delta_bic_slope_err):.2g}, "
              f"{int(c.n_sizes)} sizes")


def _register_paper_table(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper-table",
        help="the paper's cases (arXiv 2209.05311) fitted in both fit modes of the radii, beside its values",
        description="Find the runs of the paper's cases (N = 42876: k_n = 2e5 phi = 0.70 +30 %; k_n = 2000 "
                    "phi = 0.647 +10 % and +30 %; k_n = 2000 phi = 0.649 +30 %) among the inputs, fit all "
                    "seeds of each case jointly with physical and with floating radii, and write "
                    "PREFIX.nc, PREFIX.csv and PREFIX.md: class, kappa with its interval, d0, beside the "
                    "paper's values. Inputs are result.json files or phase maps (their run_dir variable "
                    "names each run's directory, relative to the directory the workflow ran in).",
    )
    p.add_argument("inputs", nargs="+", help="phase_map.nc and/or result.json files")
    p.add_argument("--out", required=True, help="output prefix, e.g. results/paper_table")
    p.add_argument("--configfile", nargs="*", default=[],
                   help="config files merged over config/config.yaml, as the workflow read them; their "
                        "analysis section gives the fit options")
    p.add_argument("-d", "--directory", default=".",
                   help="the workflow's working directory: where config/config.yaml is and the phase "
                        "map's run_dir paths start (default: the current directory)")
    p.add_argument("--n-atoms", type=int, default=None,
                   help="match runs of this N instead of the paper's 42876 (e.g. a smaller study)")
    p.set_defaults(func=_cmd_paper_table)


def _cmd_paper_table(args: argparse.Namespace) -> int:
    from kappamap.config import load_config
    from kappamap.papertable import build_paper_table, options_from_config, records_from_inputs, write_paper_table

    for path in args.inputs:
        check_input_file(path, "phase map or result record")
    out_dir = Path(args.out).parent
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: output directory does not exist")
    workdir = Path(args.directory)
    base = workdir / "config" / "config.yaml"
    config = load_config(args.configfile, base=base) if (args.configfile or base.is_file()) else None
    try:
        records = records_from_inputs(args.inputs, workdir=workdir)
    except (ValueError, FileNotFoundError) as exc:
        raise InputError(str(exc)) from None
    ds = build_paper_table(records, fit_options=options_from_config(config), n_atoms=args.n_atoms)
    for path in write_paper_table(ds, args.out):
        print(path)
    return 0


SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _register_profile,
    _register_fit,
    _register_runs,
    _register_size_scaling,


    _register_paper_table,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``kappamap`` argument parser with every subcommand of ``SUBCOMMANDS``."""
    parser = argparse.ArgumentParser(
        prog="kappamap",
        description="kappamap: displacement profiles and model fits of inflation runs, "
                    "and the run list of a sweep.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in SUBCOMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kappamap`` console script; returns the exit status.

    A bad input (missing, empty, binary or malformed file, impossible option)
    prints one line ``kappamap: error: ...`` naming it and returns 2.
    """
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, OSError) as exc:
        message = str(exc) if isinstance(exc, InputError) else _os_message(exc)
        print(f"kappamap {args.command}: error: {message}", file=sys.stderr)
        return 2


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
