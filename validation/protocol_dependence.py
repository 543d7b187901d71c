"""Does the relaxation protocol of the inflation change the response? Paired, on a workflow's own packings.

arXiv 2209.05311 relaxes with damped molecular dynamics; the workflow's default is FIRE
(docs/relaxation.md).  The two can end in different minima, and near jamming the
inflation's rearrangements are where they differ most.  This script takes the packings of
a finished workflow run (``RUNS_DIR``: the ``pack/`` directories of every seed matching
``--match``), relaxes the inflation of each packing again with ``--protocol`` (LAMMPS, one
rank per run, ``--jobs`` at a time), and compares it, seed by seed, with the workflow's own
inflation of the same packing: contacts changed, signed kappa, delta_bic and class of each
run (both re-analysed here by :func:`kappamap.analysis.analyse_run` with its defaults), and
the joint fit of all seeds of each protocol (:func:`kappamap.phasemap.fit_point`, the
summary's own fit), and both protocols' joint fits of the seeds usable under both
(``workflow_paired``, ``new_paired``).

    .venv/bin/python validation/protocol_dependence.py RUNS_DIR \\
        --match n_atoms~42876/k_n~2000/phi~0.6470 --inflation 10 --protocol damped-md \\
        --max-steps 300000 --jobs 2 --work WORK_DIR \\
        --out validation/results/protocol_dependence_n42876.json

``WORK_DIR`` keeps each new run's dumps, log, profile and ``result.json`` (large; a rerun
skips the runs whose ``result.json`` exists).  A relaxation that reaches ``--max-steps``
is kept and flagged (``converged`` false) and left out of its protocol's joint fit, as the
workflow leaves out a run that did not converge.  Run again with a larger ``--max-steps`` (the
total per inflation), such a run is continued from the state it reached, for the steps left,
instead of being started again: damped MD zeroes the velocities at its limit, so the
continuation differs from an uninterrupted run with the larger limit by one more restart from
rest (the loop restarts from rest after every segment anyway).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import sys
import time
from pathlib import Path
from typing import Any

from kappamap.analysis import analyse_run
from kappamap.lammps import parse_log
from kappamap.phasemap import exclusion_reason, fit_point
from kappamap.simulate import run_inflation
from kappamap.sizescaling import signed_kappa

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, git_commit, shown_path, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
#: the fields of each run and of each joint fit kept in the results
RUN_FIELDS = ("steps", "loop_seconds", "steps_total", "loop_seconds_total", "segments_total", "converged",
              "stop_reason", "final_max_force", "contacts_changed_fraction",
              "pressure_over_k_n")
FIT_FIELDS = ("response", "delta_bic", "kappa2", "kappa2_lo", "kappa2_hi", "kappa", "reason", "n_seeds_used")


def signed(kappa2: float) -> float:
    """sign(kappa2) sqrt|kappa2| [1/lj length], as a float for the JSON (:func:`kappamap.sizescaling.signed_kappa`)."""
    return float(signed_kappa(kappa2))


def packings(runs: Path, match: list[str]) -> list[Path]:
    """The ``pack/`` directories (with ``pack.json``) under ``runs`` whose path contains every ``match``."""
    found = sorted(p.parent for p in runs.rglob("pack/pack.json"))
    return [p for p in found if all(m in p.as_posix() for m in match)]


def reinflate(pack_dir: Path, inflation: float, protocol: str, work: Path, max_steps: int | None) -> dict[str, Any]:
    """Relax the inflation of one packing with ``protocol`` and analyse it; the result record (cached in ``work``).

    A cached relaxation that stopped at a step limit below ``max_steps`` is continued from
    its state (:func:`kappamap.simulate.run_inflation` with ``resume_from``) for the steps
    that are left, in a sibling directory ``PROTOCOL+resumed-K``; ``steps_total``,
    ``loop_seconds_total`` and ``segments_total`` of the record count every part.
    """
    record = json.loads((pack_dir / "pack.json").read_text())
    seed = int(record["parameters"]["seed"])
    record = {**record, "parameters": {**record["parameters"], "protocol": protocol}}
    base = work / f"seed~{seed}" / f"inflation~{inflation:.2f}"
    limit = int(max_steps if max_steps is not None else record["parameters"]["max_steps"])
    out, previous, part = base / protocol, None, 0
    while True:
        done = out / "result.json"
        if done.exists():
            result = json.loads(done.read_text())
        else:
            left = limit - (previous["inflation"]["steps_total"] if previous else 0)
            resume = None if previous is None else Path(previous["work_dir"]) / "state.dump"
            run = run_inflation(record, inflation, pack_dir, out, out / "log.lammps", max_steps=left,
                                resume_from=resume)
            result = analyse_run(run, pack_dir / "state.dump", out / "state.dump", out / "profile.nc",
                                 out / "profile.png")
            infl = result["inflation"]
            infl["steps_total"] = infl["steps"] + (previous["inflation"]["steps_total"] if previous else 0)
            infl["loop_seconds_total"] = infl["loop_seconds"] + (
                previous["inflation"]["loop_seconds_total"] if previous else 0.0)
            done.write_text(json.dumps(result))
        infl = result["inflation"]
        infl.setdefault("steps_total", infl["steps"])
        infl.setdefault("loop_seconds_total", infl["loop_seconds"])
        # segments between restarts from rest, from the log where the record predates them
        infl.setdefault("segments", parse_log((out / "log.lammps").read_text())[1]["relax"].segments)
        infl["segments_total"] = infl["segments"] + (previous["inflation"]["segments_total"] if previous else 0)
        result["work_dir"] = str(out)  # where its files are (not in result.json)
        capped = result["inflation"].get("stop_reason") == "step limit"
        if not capped or result["inflation"]["steps_total"] >= limit:
            return result
        previous, part = result, part + 1
        out = base / f"{protocol}+resumed-{part}"


def reanalyse(run_dir: Path, work: Path) -> dict[str, Any]:
    """The workflow's own run of a packing, analysed again with :func:`analyse_run`'s defaults (files in ``work``)."""
    record = json.loads((run_dir / "run.json").read_text())
    out = work / f"seed~{int(record['parameters']['seed'])}" / run_dir.name / "workflow"
    out.mkdir(parents=True, exist_ok=True)
    result = analyse_run(record, run_dir.parent / "pack" / "state.dump", run_dir / "state.dump",
                         out / "profile.nc", out / "profile.png")
    return {**result, "work_dir": str(out)}


def run_row(result: dict[str, Any]) -> dict[str, Any]:
    infl, fit = result["inflation"], result["fit"]
    return {**{k: infl.get(k) for k in RUN_FIELDS}, "converged": bool(result.get("converged")),
            "protocol": infl.get("protocol", result["parameters"]["protocol"]),
            "response": fit["response"], "delta_bic": fit["delta_bic"], "signed_kappa": signed(fit["kappa2"]),
            "d2min_mean": result["plasticity"]["d2min_mean"]}


def joint(results: list[dict[str, Any]]) -> dict[str, Any]:
    usable = [r for r in results if not exclusion_reason(r)]
    fit = fit_point(usable)
    out = {k: fit.get(k) for k in FIT_FIELDS}
    out["signed_kappa"] = signed(fit["kappa2"])
    out["signed_kappa_interval"] = [signed(fit["kappa2_lo"]), signed(fit["kappa2_hi"])]
    out["seeds"] = sorted(int(r["parameters"]["seed"]) for r in usable)
    out["left_out"] = {int(r["parameters"]["seed"]): exclusion_reason(r) for r in results if exclusion_reason(r)}
    return out


def pair_figure(own: list[dict[str, Any]], new: list[dict[str, Any]], protocol: str, path: Path) -> None:
    """r^2 d_r [lj length^3] of each packing under both protocols, one panel per seed (PNG).

    Classically r^2 d_r = A (r_out^3 - r^3) falls monotonically to 0 at the wall; screening
    makes it rise and turn over.  Each panel's title gives both runs' contacts changed, delta_bic and signed kappa.
    """
    import matplotlib
    import xarray as xr

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(own)
    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False, sharex=True,
                             layout="constrained")
    for ax, a, b in zip(axes.flat, own, new):
        for result, colour in ((a, "tab:blue"), (b, "tab:red")):
            with xr.open_dataset(Path(result["work_dir"]) / "profile.nc") as prof:
                r, d, e = prof["r"].values, prof["d_r"].values, prof["d_r_sem"].values
            infl, fit = result["inflation"], result["fit"]
            label = (f"{infl.get('protocol', result['parameters']['protocol'])}: "
                     f"{100 * infl['contacts_changed_fraction']:.1f} % changed, dBIC {fit['delta_bic']:.1f}, "
                     f"kappa {signed(fit['kappa2']):.2f}" + ("" if result.get("converged") else " (not converged)"))
            ax.errorbar(r, r**2 * d, yerr=r**2 * e, fmt="o-", ms=2.5, lw=0.8, color=colour, label=label)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(f"seed {int(a['parameters']['seed'])}", fontsize=9)
        ax.legend(fontsize=6, loc="lower left")
        ax.tick_params(labelsize=7)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("r [lj length]", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("r^2 d_r [lj length^3]", fontsize=8)
    p0 = own[0]["parameters"]
    fig.suptitle(f"The same packings, inflated by {own[0]['inflation']['inflation_percent']:g} % and relaxed by "
                 f"{own[0]['parameters']['protocol']} (blue) and {protocol} (red)\nN = {p0['n_atoms']}, k_n = "
                 f"{p0['k_n']:g} lj pressure, phi = {p0['phi']:g}; kappa in 1/lj length (< 0: fast decay)",
                 fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, help="a workflow's results/runs tree")
    ap.add_argument("--match", action="append", default=[], help="path part every packing must contain (repeatable)")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="only the packings of these seeds (default every seed that matches)")
    ap.add_argument("--inflation", type=float, default=10.0, help="inflation [percent] (default 10)")
    ap.add_argument("--protocol", default="damped-md", choices=["damped-md", "fire"])
    ap.add_argument("--max-steps", type=int, default=None,
                    help="step limit of each damped-MD relaxation (default: the packing's max_steps)")
    ap.add_argument("--jobs", type=int, default=2, help="LAMMPS runs at a time, one rank each (default 2)")
    ap.add_argument("--work", type=Path, required=True, help="directory for the new runs' files")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "protocol_dependence.json")
    ap.add_argument("--figure", type=Path, default=None,
                    help="also draw r^2 d_r of every packing under both protocols into this PNG")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    commit = git_commit()
    packs = packings(args.runs, args.match)
    if args.seeds is not None:
        packs = [p for p in packs if int(json.loads((p / "pack.json").read_text())["parameters"]["seed"]) in args.seeds]
    if not packs:
        raise SystemExit(f"no packing under {args.runs} matches {args.match}")
    own_dirs = [p.parent / f"inflation~{args.inflation:.2f}" for p in packs]
    missing = [str(d) for d in own_dirs if not (d / "run.json").exists()]
    if missing:
        raise SystemExit(f"the workflow has no +{args.inflation:g} % run of these packings: {missing}")
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs) as pool:
        new = list(pool.map(reinflate, packs, [args.inflation] * len(packs), [args.protocol] * len(packs),
                            [args.work] * len(packs), [args.max_steps] * len(packs)))
    own = [reanalyse(d, args.work) for d in own_dirs]
    rows = []
    for a, b in zip(own, new):
        seed = int(a["parameters"]["seed"])
        row_a, row_b = run_row(a), run_row(b)
        rows.append({"seed": seed, "workflow": row_a, "new": row_b,
                     "signed_kappa_difference": row_b["signed_kappa"] - row_a["signed_kappa"],
                     "delta_bic_difference": b["fit"]["delta_bic"] - a["fit"]["delta_bic"]})
        print(f"seed {seed}: {a['inflation']['protocol']} {rows[-1]['workflow']['response']} "
              f"(delta_bic {a['fit']['delta_bic']:.1f}, signed kappa {rows[-1]['workflow']['signed_kappa']:.3f}, "
              f"contacts changed {100 * a['inflation']['contacts_changed_fraction']:.1f} %) | {args.protocol} "
              f"{rows[-1]['new']['response']} (delta_bic {b['fit']['delta_bic']:.1f}, signed kappa "
              f"{rows[-1]['new']['signed_kappa']:.3f}, contacts changed "
              f"{100 * b['inflation']['contacts_changed_fraction']:.1f} %, {b['inflation']['steps_total']} steps, "
              f"{'converged' if b.get('converged') else 'NOT converged'})", flush=True)
    # each protocol's joint fit of its own usable seeds, and both on the seeds usable under both (paired)
    joints = {"workflow": joint(own), "new": joint(new)}
    both = [i for i, (a, b) in enumerate(zip(own, new)) if not exclusion_reason(a) and not exclusion_reason(b)]
    joints["workflow_paired"] = joint([own[i] for i in both])
    joints["new_paired"] = joint([new[i] for i in both])
    for side, f in joints.items():
        print(f"joint fit, {side}: {f['response']}, delta_bic {f['delta_bic']:.1f}, signed kappa "
              f"{f['signed_kappa']:.3f} [{f['signed_kappa_interval'][0]:.3f}, {f['signed_kappa_interval'][1]:.3f}] "
              f"per lj length, seeds {f['seeds']}", flush=True)
    payload = {
        "command": command_line(__file__, argv), "commit": commit,
        "runs": shown_path(args.runs), "match": args.match, "seeds_requested": args.seeds,
        "inflation_percent": args.inflation,
        "workflow_protocol": sorted({r["workflow"]["protocol"] for r in rows}), "new_protocol": args.protocol,
        "max_steps": args.max_steps, "lammps_version": sorted({r.get("lammps_version", "unknown") for r in new}),
        "units": "signed kappa in 1/lj length (sign(kappa2) sqrt|kappa2|); loop_seconds in s; the rest dimensionless",
        "seeds": rows, "joint_fits": joints, "seconds": time.perf_counter() - t0,
    }
    write_results(args.out, payload)
    print(f"wrote {args.out}")
    if args.figure is not None:
        pair_figure(own, new, args.protocol, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
