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

Each try runs once serially (``workers=1``) and once with the joint fits in
``--workers`` processes (``kappamap.phasemap.fit_points``, forked from the
aggregating process); the two summaries are checked identical.  Memory of the
parallel runs, measured two ways: ``peak_rss_sum_mib`` is the parent's peak RSS
plus every worker's peak RSS (VmHWM, sampled every 50 ms until the worker
ends), which counts the pages a forked worker still shares with the parent once
per process (an upper bound); ``peak_pss_mib`` is the largest sampled sum of
the proportional set sizes (``/proc/PID/smaps_rollup`` Pss: shared pages split
between the processes sharing them) of the parent and its workers.

    .venv/bin/python bench/bench_aggregation.py --records RUNS_DIR [--points 1250] [--seeds 8] [--tries 3] [--workers 2]

RUNS_DIR holds records with their covariances (``validation/reanalyse.py`` makes
them from older runs).  Each try is a fresh process on the same records; the
median try's figures are reported, with every try's total.  Prints the figures
and merges them into bench/results/workflow.json (``aggregate_*`` serial,
``aggregate_parallel_*`` with the workers).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "workflow.json"

AGGREGATE = """
import contextlib, json, resource, sys, time
from pathlib import Path
import kappamap.phasemap as pm
records_dir, out_dir, workers = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
paths = sorted(records_dir.glob("*.json"))
pause = contextlib.ExitStack()  # the collector paused, as scripts/phase_map.py does around the aggregation
pause.enter_context(pm.cyclic_gc_paused())
t0 = time.perf_counter()
records = pm.read_records(paths)
t_read = time.perf_counter()
ds = pm.build_phase_map(records)
pm.write_netcdf(ds, out_dir / "phase_map.nc")
t1 = time.perf_counter()
# per-stage breakdown of the summary, timed where build_summary calls them: the joint fits (with
# workers, the wait for them after this process's own share: crossovers and display profiles),
# and the crossovers
stage = {"joint_fits_s": 0.0, "crossover_s": 0.0}
fitting_points, build_crossover = pm.fitting_points, pm.build_crossover
def timed(name, fn):
    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            stage[name] += time.perf_counter() - t
    return wrapper
@contextlib.contextmanager
def timed_fitting(*a, **k):
    with fitting_points(*a, **k) as results:
        yield timed("joint_fits_s", results)
pm.fitting_points = timed_fitting
pm.build_crossover = timed("crossover_s", build_crossover)
summary = pm.build_summary(records, workers=workers)
pm.write_netcdf(summary, out_dir / "summary.nc")
t2 = time.perf_counter()
pause.close()
parent_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
figures = {"records": len(paths), "workers": workers, "read_s": t_read - t0, "phase_map_s": t1 - t0,
           "summary_s": t2 - t1, "total_s": t2 - t0, **{"summary_" + k: v for k, v in stage.items()},
           "points": int(summary.sizes.get("phi", 0) and (summary["n_seeds"] > 0).sum()),
           "peak_rss_mib": parent_mib}
if workers > 1:  # the largest peak of one worker (the workers have ended: the pool is shut down)
    figures["children_max_rss_mib"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps(figures))
"""


def _proc_kib(pid: int, name: str, field: str) -> int | None:
    """A field in kB of /proc/PID/status or smaps_rollup; None once the process is gone."""
    try:
        for line in Path(f"/proc/{pid}/{name}").read_text().splitlines():
            if line.startswith(field):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _children(pid: int) -> set[int]:
    kids: set[int] = set()
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            kids.update(int(p) for p in (task / "children").read_text().split())
    except OSError:
        pass
    return kids


def run_sampled(cmd: list[str], env: dict[str, str], period: float = 0.05) -> dict:
    """Run the aggregation; sample, from outside, its worker processes' memory every ``period`` s.

    Returns the aggregation's figures and the worker memory: each worker's peak RSS
    (VmHWM, last seen) and the largest sum of Pss over the aggregating process and its
    workers.  Sampling from this process keeps threads out of the process that forks.
    """
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    hwm: dict[int, int] = {}
    pss_peak = 0
    while proc.poll() is None:
        kids = _children(proc.pid)
        if kids:
            total = _proc_kib(proc.pid, "smaps_rollup", "Pss:") or 0
            for pid in kids:
                peak = _proc_kib(pid, "status", "VmHWM:")
                if peak is not None:
                    hwm[pid] = max(hwm.get(pid, 0), peak)
                total += _proc_kib(pid, "smaps_rollup", "Pss:") or 0
            pss_peak = max(pss_peak, total)
        time.sleep(period)
    out, err = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"aggregation failed (exit {proc.returncode}):\n{err}")
    figures = json.loads(out.strip().splitlines()[-1])
    if hwm:
        figures.update(worker_processes_seen=len(hwm), worker_peak_rss_mib=sorted(v / 1024 for v in hwm.values()),
                       peak_rss_sum_mib=figures["peak_rss_mib"] + sum(hwm.values()) / 1024,
                       peak_pss_mib=pss_peak / 1024)
    return figures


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


def _median_try(results: list[dict]) -> dict:
    return sorted(results, key=lambda r: r["total_s"])[len(results) // 2]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=Path, required=True, help="directory tree of real result.json records")
    ap.add_argument("--points", type=int, default=1250)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--output", type=Path, default=OUT)
    ap.add_argument("--tries", type=int, default=3, help="fresh processes timed; the median try is reported")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes of the parallel joint fits (default: 2 where there are 2 cores)")
    args = ap.parse_args(argv)
    if args.workers < 2:
        raise SystemExit(f"--workers {args.workers}: the parallel figures need at least 2 workers")
    points = real_points(args.records)
    with tempfile.TemporaryDirectory() as tmp:
        records_dir = Path(tmp) / "records"
        records_dir.mkdir()
        n = write_records(records_dir, points, args.points, args.seeds)
        load_before = os.getloadavg()
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        results: dict[int, list[dict]] = {1: [], args.workers: []}
        loads: dict[int, list[list[float]]] = {1: [], args.workers: []}
        for _ in range(max(1, args.tries)):
            for workers in results:  # serial and parallel tries alternate, so that drift hits both
                out_dir = Path(tmp) / f"workers{workers}"
                out_dir.mkdir(exist_ok=True)
                results[workers].append(run_sampled([sys.executable, "-c", AGGREGATE, str(records_dir),
                                                     str(out_dir), str(workers)], env))
                loads[workers].append(list(os.getloadavg()))
        import xarray as xr
        with xr.open_dataset(Path(tmp) / "workers1" / "summary.nc") as serial, \
                xr.open_dataset(Path(tmp) / f"workers{args.workers}" / "summary.nc") as parallel:
            identical = serial.load().identical(parallel.load())
    serial, parallel = _median_try(results[1]), _median_try(results[args.workers])
    figures = {f"aggregate_{k}": v for k, v in serial.items()} | {
        "aggregate_tries_total_s": [r["total_s"] for r in results[1]],
        "aggregate_tries_peak_rss_mib": [r["peak_rss_mib"] for r in results[1]],
        "aggregate_tries_load_average_after": loads[1],
        "aggregate_records_source": f"{sum(map(len, points))} real records in {len(points)} points, "
                                    f"copied to {args.points} points x {args.seeds} seeds",
        "aggregate_records_written": n, "aggregate_load_average_before": list(load_before),
        "aggregate_load_average_after": list(os.getloadavg()),
        "aggregate_target_s": 10, "aggregate_target_mib": 1024}
    figures |= {f"aggregate_parallel_{k}": v for k, v in parallel.items()} | {
        "aggregate_parallel_tries_total_s": [r["total_s"] for r in results[args.workers]],
        "aggregate_parallel_tries_peak_pss_mib": [r["peak_pss_mib"] for r in results[args.workers]],
        "aggregate_parallel_tries_load_average_after": loads[args.workers],
        "aggregate_parallel_speedup": serial["total_s"] / parallel["total_s"],
        "aggregate_every_try": {"serial": results[1], "parallel": results[args.workers]},
        "aggregate_parallel_summary_identical": identical,
        "aggregate_parallel_memory_note": "peak_rss_sum_mib: parent peak RSS + each worker's sampled peak RSS "
                                          "(shared copy-on-write pages counted in every process; upper bound); "
                                          "peak_pss_mib: largest sampled sum of Pss of parent and workers"}
    for key, value in figures.items():
        if key == "aggregate_every_try":
            continue
        print(f"{key:44s} {value:.4g}" if isinstance(value, float) else f"{key:44s} {value}")
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(previous | figures, indent=1) + "\n")
    print(f"wrote {args.output}")
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
