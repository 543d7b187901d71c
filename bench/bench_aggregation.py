"""Benchmark of the aggregation of 10^4 real run records into the phase map and the summary.

The records are copies of real result records (``result.json``, with their
shell covariances ``d_r_cov``), for example the 96 runs at N = 4000 of
``validation/seed_scatter.yaml`` (12 points x 8 seeds): 1250 parameter points
of 8 seeds each.  Point p takes the seeds of real point ``p mod (number of
real points)``, so every joint fit is a fit of real seed profiles (no seed
used twice); only the coordinates are changed.  Timed in a fresh process (so
that the peak memory is the aggregation's): reading the records, the phase
map (``build_phase_map``, written to netCDF), and the summary
(``build_summary``: 1250 joint fits of 8 seeds and the crossovers), with a
per-stage breakdown of the summary.  Target: 10 s and 1 GiB in all.

    .venv/bin/python bench/bench_aggregation.py --records RUNS_DIR [--points 1250] [--seeds 8] [--tries 3]

RUNS_DIR holds records with their covariances (``validation/reanalyse.py`` makes
them from older runs).  Each try is a fresh process on the same records; the
median try's figures are reported, with every try's total.  Prints the figures
and merges them into bench/results/workflow.json.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "workflow.json"

AGGREGATE = """
import contextlib, json, resource, sys, time
from pathlib import Path
import kappamap.phasemap as pm
paths = sorted(Path(sys.argv[1]).glob("*.json"))
pause = contextlib.ExitStack()  # the collector paused, as scripts/phase_map.py does around the aggregation
pause.enter_context(pm.cyclic_gc_paused())
t0 = time.perf_counter()
records = pm.read_records(paths)
t_read = time.perf_counter()
ds = pm.build_phase_map(records)
pm.write_netcdf(ds, Path(sys.argv[1]) / "phase_map.nc")
t1 = time.perf_counter()
# per-stage breakdown of the summary: the joint fits and the crossovers are timed where they are called
stage = {"joint_fits_s": 0.0, "crossover_s": 0.0}
fit_point, build_crossover = pm.fit_point, pm.build_crossover
def timed(name, fn):
    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            stage[name] += time.perf_counter() - t
    return wrapper
pm.fit_point = timed("joint_fits_s", fit_point)
pm.build_crossover = timed("crossover_s", build_crossover)
summary = pm.build_summary(records)
pm.write_netcdf(summary, Path(sys.argv[1]) / "summary.nc")
t2 = time.perf_counter()
pause.close()
print(json.dumps({"records": len(paths), "read_s": t_read - t0, "phase_map_s": t1 - t0, "summary_s": t2 - t1,
                  "total_s": t2 - t0, **{"summary_" + k: v for k, v in stage.items()},
                  "points": int(summary.sizes.get("phi", 0) and (summary["n_seeds"] > 0).sum()),
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def real_points(root: Path) -> list[list[dict]]:
    """Real result records grouped by their coordinates (parameters without the seed, and the inflation)."""
    groups: dict = collections.defaultdict(list)
    for path in sorted(root.rglob("result.json")):
        rec = json.loads(path.read_text())
        if "d_r_cov" not in rec.get("profile", {}):
            # without it every joint fit falls back to diagonal errors (and looks for profile.nc):
            # a different, cheaper computation than the one the benchmark is about
            raise SystemExit(f"{path}: the record's profile has no shell covariance d_r_cov; re-analyse the "
                             f"runs first (validation/reanalyse.py --runs RUNS_DIR --out NEW_DIR) and pass "
                             f"NEW_DIR/runs as --records")
        key = json.dumps({k: v for k, v in rec["parameters"].items() if k != "seed"}, sort_keys=True) + str(
            rec["inflation"]["inflation_percent"])
        groups[key].append(rec)
    return [v for _, v in sorted(groups.items())]


def write_records(directory: Path, points: list[list[dict]], n_points: int, n_seeds: int) -> int:
    i = 0
    for p in range(n_points):
        k_n, phi, inflation = 1000.0 * 2 ** (p // 100), round(0.60 + 0.01 * (p // 10 % 10), 4), 5.0 + 5 * (p % 10)
        # (distinct coordinates for every p: 10 inflations x 10 phi per k_n)
        seeds = points[p % len(points)]
        for s in range(n_seeds):
            rec = json.loads(json.dumps(seeds[s % len(seeds)]))
            rec["parameters"].update(k_n=k_n, phi=phi, seed=s + 1)
            rec["inflation"]["inflation_percent"] = inflation
            rec["run_dir"] = str(directory / f"run{i:05d}")  # no profile.nc there: the record's own covariance
            (directory / f"{i:05d}.json").write_text(json.dumps(rec))
            i += 1
    return i


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=Path, required=True, help="directory tree of real result.json records")
    ap.add_argument("--points", type=int, default=1250)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--output", type=Path, default=OUT)
    ap.add_argument("--tries", type=int, default=3, help="fresh processes timed; the median try is reported")
    args = ap.parse_args(argv)
    points = real_points(args.records)
    with tempfile.TemporaryDirectory() as tmp:
        n = write_records(Path(tmp), points, args.points, args.seeds)
        load_before = os.getloadavg()
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        results = []
        for _ in range(max(1, args.tries)):
            proc = subprocess.run([sys.executable, "-c", AGGREGATE, tmp], check=True, capture_output=True,
                                  text=True, env=env)
            results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        result = sorted(results, key=lambda r: r["total_s"])[len(results) // 2]
    figures = {f"aggregate_{k}": v for k, v in result.items()} | {
        "aggregate_tries_total_s": [r["total_s"] for r in results],
        "aggregate_tries_peak_rss_mib": [r["peak_rss_mib"] for r in results],
        "aggregate_records_source": f"{sum(map(len, points))} real records in {len(points)} points, "
                                    f"copied to {args.points} points x {args.seeds} seeds",
        "aggregate_records_written": n, "aggregate_load_average_before": list(load_before),
        "aggregate_load_average_after": list(os.getloadavg()),
        "aggregate_target_s": 10, "aggregate_target_mib": 1024}
    for key, value in figures.items():
        print(f"{key:36s} {value:.4g}" if isinstance(value, float) else f"{key:36s} {value}")
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(previous | figures, indent=1) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
