"""Re-run the analysis stage of the current package on runs made earlier, and map them.

LAMMPS runs are kept as they are: every run directory (``pack/state.dump``,
``inflation~I/state.dump`` and ``run.json``) under ``--runs`` is profiled, fitted
and classified again with the current error model, fit and decision rule.  The
new per-run outputs go under ``--out`` (the original directories are not
touched), followed by the phase map, the seed-ensemble summary, the crossover
and the report figures, exactly as the workflow's ``phase_map`` and ``report``
rules make them.  ``--out`` also gets ``provenance.json``: the command, the
commit and the runs' protocol directories.

Run:

    .venv/bin/python validation/reanalyse.py --runs RUNS_DIR --out OUT_DIR [--seeds N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from kappamap.analysis import analyse_run
from kappamap.files import write_json
from kappamap.phasemap import build_phase_map, build_summary, read_records, write_netcdf
from kappamap.report import (crossover_figure, ensemble_profiles_figure, kappa_scatter_figure,
                             phase_map_figure, save_figure)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, git_commit  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="a sweep's results/runs directory")
    ap.add_argument("--out", type=Path, required=True, help="where the new analysis goes (created)")
    ap.add_argument("--seeds", type=int, default=None,
                    help="use only the first N seeds of every point (in the sweep's seed order)")
    ap.add_argument("--sweep-seeds", type=int, nargs="*", default=None,
                    help="the sweep's seeds in order (needed with --seeds)")
    args = ap.parse_args(argv)
    t0 = time.time()
    keep = set(args.sweep_seeds[: args.seeds]) if args.seeds and args.sweep_seeds else None
    results = []
    for run_json in sorted(args.runs.glob("protocol~*/n_atoms~*/k_n~*/phi~*/drag_ratio~*/seed~*/inflation~*/run.json")):
        run = run_json.parent
        record = json.loads(run_json.read_text())
        if keep is not None and int(record["parameters"]["seed"]) not in keep:
            continue
        out = args.out / "runs" / run.relative_to(args.runs)
        out.mkdir(parents=True, exist_ok=True)
        result = analyse_run(record, run.parent / "pack" / "state.dump", run / "state.dump",
                             out / "profile.nc", out / "profile.png")
        write_json(out / "result.json", result)
        results.append(out / "result.json")
    records = read_records(results)
    phase_map, summary = build_phase_map(records), build_summary(records)
    write_netcdf(phase_map, args.out / "phase_map.nc")
    write_netcdf(summary, args.out / "phase_map_summary.nc")
    for name, fig in (("crossover", crossover_figure(summary)), ("phase_map", phase_map_figure(summary)),
                      ("ensemble_profiles", ensemble_profiles_figure(summary)),
                      ("kappa_scatter", kappa_scatter_figure(phase_map, summary))):
        save_figure(fig, args.out / f"{name}.png")
    commit = git_commit()
    protocols = sorted({Path(r).relative_to(args.out / "runs").parts[0] for r in results})
    (args.out / "provenance.json").write_text(json.dumps({
        "command": command_line(__file__, argv), "commit": commit, "runs": len(records),
        "protocol_directories": protocols, "seconds": time.time() - t0}, indent=1) + "\n")
    print(f"{len(records)} runs re-analysed into {args.out} in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
