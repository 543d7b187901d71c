"""Console script ``kappamap``.

Each subcommand is one ``_register_<name>(subparsers)`` function that adds its
parser and sets ``func``; add a new one to ``SUBCOMMANDS``.  ``pack``,
``inflate`` and ``analyse`` are the workflow's per-run steps (its rules call
them from ``shell:``); each logs to ``--log`` and, when it fails, writes the
traceback there and one line with the reason to stderr, and exits with status 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kappamap.files import InputError, check_input_file, check_output_file, json_safe

__all__ = ["main", "build_parser", "SUBCOMMANDS", "json_safe", "JsonOption", "put_console_script_on_path"]


def put_console_script_on_path() -> None:
    """Put the directory of this Python's ``kappamap`` console script first on ``PATH``.

    The workflow's rules call ``kappamap`` from ``shell:``; this makes it the one
    installed with the Python that runs Snakemake (a virtual environment need not
    be activated).  A software environment (``--sdm conda``) is activated later,
    per job, and puts its own first.
    """
    import os

    scripts = str(Path(sys.executable).parent)
    path = os.environ.get("PATH", "")
    if path.split(os.pathsep)[0] != scripts:
        os.environ["PATH"] = os.pathsep.join([scripts, path]) if path else scripts


class JsonOption(dict):
    """A mapping whose ``str`` is one JSON object: a value for a JSON command-line option.

    A workflow rule passes its ``params`` mapping to ``kappamap pack`` or ``analyse``
    as ``{params.name:q}``.  Its ``repr`` stays that of the plain dict, which
    Snakemake records to decide whether the parameters changed, so passing a
    mapping this way reruns nothing.
    """

    def __str__(self) -> str:
        return json.dumps(self, sort_keys=True, allow_nan=False)

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)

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
              f"[{float(c.kappa_inf_lo):.3g}, {float(c.kappa_inf_hi):.3g}] 1/lj length "
              f"({args.level:g}; 0.95: [{float(c.kappa_inf_lo_95):.3g}, {float(c.kappa_inf_hi_95):.3g}]), "
              f"d(delta_bic)/d(ln N) = {float(c.delta_bic_slope):.3g} +- {float(c.delta_bic_slope_err):.2g}, "
              f"{int(c.n_sizes)} sizes")


def _register_paper_table(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper-table",
        help="the paper's cases (arXiv 2209.05311) fitted in both fit modes of the radii, beside its values",
        description="Find the runs of the paper's cases (N = 42876: k_n = 2e5 phi = 0.70 +30 %; k_n = 2000 "
                    "phi = 0.647 and 0.649, +10 % and +30 %) among the inputs, fit all "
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
    p.add_argument("--figures", action="store_true",
                   help="also draw the joint fit of every case that has runs (physical radii), seed by seed: "
                        "PREFIX_<case>.png")
    p.set_defaults(func=_cmd_paper_table)


def _cmd_paper_table(args: argparse.Namespace) -> int:
    from kappamap.config import load_config
    from kappamap.papertable import (PAPER_CASES, build_paper_table, case_figures, case_slug, options_from_config,
                                     records_from_inputs, write_paper_table)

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
    options = options_from_config(config)
    ds = build_paper_table(records, fit_options=options, n_atoms=args.n_atoms)
    for path in write_paper_table(ds, args.out):
        print(path)
    if args.figures:
        figures = case_figures(records, fit_options=options, n_atoms=args.n_atoms)
        for case in (c for c in PAPER_CASES if c.name in figures):
            path = Path(f"{args.out}_{case_slug(case)}.png")
            figures[case.name].savefig(path, dpi=110)
            print(path)
    return 0


class RunFailed(Exception):
    """A per-run step failed; the message is the reason, the traceback is in the step's log."""


def _json_object(text: str, option: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{option}: not a JSON object ({exc})") from None
    if not isinstance(value, dict):
        raise InputError(f"{option}: not a JSON object, got {type(value).__name__}")
    return value


def _add_run_options(p: argparse.ArgumentParser, lammps: bool) -> None:
    p.add_argument("--log", default=None,
                   help="append progress, warnings and, on failure, the traceback to this file")
    if not lammps:
        return
    p.add_argument("--lammps-log", default=None,
                   help="LAMMPS log (default: log.lammps beside --record)")
    p.add_argument("--ranks", type=int, default=1, help="MPI ranks of LAMMPS (default 1: serial)")
    p.add_argument("--mpi", choices=("auto", "mpirun", "srun"), default="auto",
                   help="MPI launcher for more than one rank (default auto: srun inside a SLURM job, "
                        "else mpirun)")
    p.add_argument("--omp-threads", type=int, default=0,
                   help="OpenMP threads per rank with LAMMPS's OPENMP package (default 0: off)")
    p.add_argument("--templates", default=None,
                   help="directory of the LAMMPS input templates (default: the package's own)")


def _launcher(args: argparse.Namespace) -> Any:
    from kappamap.lammps import Launcher

    if args.ranks < 1:
        raise InputError(f"--ranks {args.ranks}: must be at least 1")
    if args.omp_threads < 0:
        raise InputError(f"--omp-threads {args.omp_threads}: must be at least 0")
    return Launcher(ranks=args.ranks, mpi=args.mpi, omp_threads=args.omp_threads)


def _templates(args: argparse.Namespace) -> Path:
    from kappamap.simulate import TEMPLATES

    if args.templates is None:
        return Path(TEMPLATES)
    path = Path(args.templates)
    if not path.is_dir():
        raise InputError(f"{path}: template directory does not exist")
    return path


def _logged(step: Callable[[argparse.Namespace, Any], int]) -> Callable[[argparse.Namespace], int]:
    """Run ``step(args, log)`` with the ``kappamap`` loggers (and warnings) sent to ``args.log``.

    A bad input is logged and re-raised (one line, status 2); any other failure
    is logged with its traceback and becomes :class:`RunFailed` (one line, status 1).
    """

    def run(args: argparse.Namespace) -> int:
        import logging

        from kappamap.logs import log_to_file

        if args.log is not None:
            check_output_file(args.log)
            log = log_to_file(args.log, f"kappamap.{args.command}", capture_warnings=True)
        else:  # without a log file the reason of a failure is the one line on stderr
            logging.getLogger("kappamap").addHandler(logging.NullHandler())
            log = logging.getLogger(f"kappamap.{args.command}")
        try:
            return step(args, log)
        except InputError as exc:
            log.error("%s", exc)
            raise
        except Exception as exc:
            log.exception("%s failed", args.command)
            where = f" (traceback in {args.log})" if args.log else ""
            raise RunFailed(f"{type(exc).__name__}: {exc}{where}") from exc

    return run


def _register_pack(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pack", help="build and relax one packing in LAMMPS (the workflow's rule pack)",
        description="Place the spheres of one packing at random in a spherical wall, compress and relax "
                    "them in LAMMPS (kappamap.simulate.run_packing). Writes state.dump, state.data and "
                    "stage.json into the directory of --record, and the record itself: parameters, seed, "
                    "protocol, LAMMPS version, the relaxation and the measured state.")
    p.add_argument("parameters",
                   help="the packing as one JSON object with the fields of kappamap.protocol.PackParams: "
                        "n_atoms, k_n [lj pressure], phi, drag_ratio, seed, and optionally the simulation "
                        "settings (gamma_n, protocol, fire, ...; their defaults otherwise)")
    p.add_argument("--record", required=True, help="output packing record (pack.json)")
    _add_run_options(p, lammps=True)
    p.set_defaults(func=_logged(_cmd_pack))


def _cmd_pack(args: argparse.Namespace, log: Any) -> int:
    from kappamap.simulate import PackParams, run_packing, write_json

    fields = _json_object(args.parameters, "parameters")
    try:
        params = PackParams(**fields)
    except (TypeError, ValueError) as exc:
        raise InputError(f"parameters: {exc}") from None
    record_path = check_output_file(args.record)
    lammps_log = check_output_file(args.lammps_log or record_path.parent / "log.lammps")
    launcher, templates = _launcher(args), _templates(args)
    log.info("packing %s (protocol %s) on %d rank(s): r_out = %r lj length, dt = %r lj time", params,
             params.protocol, launcher.ranks, params.r_out, params.dt)
    record = run_packing(params, out=record_path.parent, log=lammps_log, launcher=launcher, templates=templates)
    pack = record["pack"]
    log.info("relaxation: %d steps, stop: %s, converged = %s, static max force %.3g lj force, healthy = %s",
             pack["steps"], pack["stop_reason"], pack["converged"], pack["final_max_force"], pack["healthy"])
    write_json(record_path, record)
    return 0


def _register_inflate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "inflate", help="inflate the centre sphere of one packing and relax again (the workflow's rule inflate)",
        description="Grow the centre sphere of a packing made by 'kappamap pack' and relax the packing again "
                    "in LAMMPS (kappamap.simulate.run_inflation). Reads state.data and state.dump beside "
                    "PACK_RECORD, writes state.dump and stage.json into the directory of --record, and the "
                    "run record: the packing record with the inflation's relaxation, state and contact "
                    "changes.")
    p.add_argument("pack_record", metavar="PACK_RECORD", help="packing record (pack.json) of 'kappamap pack'")
    p.add_argument("--inflation", type=float, required=True,
                   help="growth of the centre sphere's radius [percent], in (0, 100)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="step limit of a damped-MD relaxation (default: the packing's)")
    p.add_argument("--max-iterations", type=int, default=None,
                   help="iteration limit of a FIRE relaxation (default: the packing's fire.max_iterations)")
    p.add_argument("--record", required=True, help="output run record (run.json)")
    _add_run_options(p, lammps=True)
    p.set_defaults(func=_logged(_cmd_inflate))


def _cmd_inflate(args: argparse.Namespace, log: Any) -> int:
    from kappamap.files import check_text_file
    from kappamap.simulate import run_inflation, write_json

    pack_path = check_text_file(args.pack_record, "packing record")
    try:
        pack_record = json.loads(pack_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{pack_path}: not a JSON record ({exc})") from None
    if not isinstance(pack_record, dict) or "parameters" not in pack_record or "pack" not in pack_record:
        raise InputError(f"{pack_path}: not a packing record of 'kappamap pack' (no parameters or pack)")
    for name in ("state.data", "state.dump"):
        check_text_file(pack_path.parent / name, f"packing {name} beside the record")
    if not 0.0 < args.inflation < 100.0:
        raise InputError(f"--inflation {args.inflation}: must lie in (0, 100) percent")
    for option, value in (("--max-steps", args.max_steps), ("--max-iterations", args.max_iterations)):
        if value is not None and value < 1:
            raise InputError(f"{option} {value}: must be at least 1")
    record_path = check_output_file(args.record, [pack_path])
    lammps_log = check_output_file(args.lammps_log or record_path.parent / "log.lammps")
    launcher, templates = _launcher(args), _templates(args)
    log.info("inflating by %s percent on %d rank(s)", args.inflation, launcher.ranks)
    record = run_inflation(pack_record, args.inflation, pack_dir=pack_path.parent, out=record_path.parent,
                           log=lammps_log, launcher=launcher, templates=templates, max_steps=args.max_steps,
                           max_iterations=args.max_iterations)
    infl = record["inflation"]
    log.info("relaxation: %d steps, stop: %s, converged = %s, static max force %.3g lj force, "
             "contacts changed %d", infl["steps"], infl["stop_reason"], infl["converged"],
             infl["final_max_force"], infl["contacts_changed"])
    write_json(record_path, record)
    return 0


def _register_analyse(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyse", help="profile, both fits, D2min and figure of one run (the workflow's rule analyse)",
        description="Profile the radial displacement between the packing's and the run's dumps, fit both "
                    "models, measure D2min and draw the run's figure (kappamap.analysis.analyse_run). "
                    "Writes the profile (netCDF), the figure and the result record: the run record with "
                    "the profile, the fits and the classification.")
    p.add_argument("run_record", metavar="RUN_RECORD", help="run record (run.json) of 'kappamap inflate'")
    p.add_argument("--before", required=True, help="dump of the packing (before inflation)")
    p.add_argument("--after", required=True, help="dump of the run (after inflation and relaxation)")
    p.add_argument("--profile", required=True, help="output profile (.nc)")
    p.add_argument("--figure", required=True, help="output figure (.png)")
    p.add_argument("--result", required=True, help="output result record (result.json)")
    p.add_argument("--analysis", default="{}",
                   help="options of kappamap.analysis.analyse_run as one JSON object, the keys of the "
                        "workflow's analysis: section (shell_width [lj length], min_count, r_min, r_max, "
                        "d2min_cutoff, radii, ...); default {}: their defaults")
    _add_run_options(p, lammps=False)
    p.set_defaults(func=_logged(_cmd_analyse))


def _cmd_analyse(args: argparse.Namespace, log: Any) -> int:
    import inspect

    from kappamap.analysis import analyse_run
    from kappamap.files import check_text_file, write_json

    options = _json_object(args.analysis, "--analysis")
    known = set(inspect.signature(analyse_run).parameters) - {"record", "before", "after", "profile_path",
                                                              "figure_path"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise InputError(f"--analysis: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    record_path = check_text_file(args.run_record, "run record")
    try:
        record = json.loads(record_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{record_path}: not a JSON record ({exc})") from None
    if not isinstance(record, dict) or "inflation" not in record:
        raise InputError(f"{record_path}: not a run record of 'kappamap inflate' (no inflation)")
    inputs = [record_path, check_text_file(args.before, "before dump"), check_text_file(args.after, "after dump")]
    outputs = [check_output_file(path, inputs) for path in (args.profile, args.figure, args.result)]
    if len({p.resolve() for p in outputs}) < len(outputs):
        raise InputError("--profile, --figure and --result must be three different files")
    result = analyse_run(record, args.before, args.after, args.profile, args.figure, **options)
    fit = result["fit"]
    log.info("response %s: kappa = %s +- %s 1/lj length, delta_bic = %s", fit["response"], fit["kappa"],
             fit["kappa_err"], fit["delta_bic"])
    write_json(Path(args.result), result)
    return 0


SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _register_profile,
    _register_fit,
    _register_runs,
    _register_size_scaling,
    _register_paper_table,
    _register_pack,
    _register_inflate,
    _register_analyse,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``kappamap`` argument parser with every subcommand of ``SUBCOMMANDS``."""
    parser = argparse.ArgumentParser(
        prog="kappamap",
        description="kappamap: displacement profiles and model fits of inflation runs, "
                    "the run list of a sweep, and the workflow's per-run steps (pack, inflate, analyse).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in SUBCOMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kappamap`` console script; returns the exit status.

    A bad input (missing, empty, binary or malformed file, impossible option)
    prints one line ``kappamap: error: ...`` naming it and returns 2.  A failed
    per-run step (``pack``, ``inflate``, ``analyse``) prints the reason in one
    line and returns 1; its traceback is in its ``--log``.
    """
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RunFailed as exc:
        print(f"kappamap {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except (InputError, OSError) as exc:
        message = str(exc) if isinstance(exc, InputError) else _os_message(exc)
        print(f"kappamap {args.command}: error: {message}", file=sys.stderr)
        return 2


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
