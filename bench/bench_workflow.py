"""Benchmark of the workflow layer.

1. DAG of a 10^4-run sweep: wall time of ``snakemake -n`` (target <= 30 s).
2. Aggregation of 10^4 per-run records into the phase map and the seed
   ensembles: wall time and peak memory (target <= 60 s, <= 1 GiB). The records
   are synthetic copies of one real record from a tiny run, with their
   coordinates changed.
3. Throughput of real default-sweep points (N = 4000, k_n = 2e5) with --cores 2
   against --cores 1 on the same points (target >= 1.85x).

Prints the figures and writes bench/results/workflow.json.

    python bench/bench_workflow.py [--skip-throughput | --only-throughput]
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results"
COPY = ("Snakefile", "workflow", "scripts", "config", "envs", "profiles")


def workflow_copy(path: Path) -> Path:
    path.mkdir(parents=True)
    for name in COPY:
        src = REPO / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, path / name)
    return path


def snakemake(workdir: Path, *args: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "snakemake", *args], cwd=workdir, check=True,
                   capture_output=True, text=True)
    return time.perf_counter() - start


def dag_benchmark(work: Path) -> dict:
    wf = workflow_copy(work / "dag")
    sweep = {"sweep": {"n_atoms": [500], "k_n": [1000.0 * 2**i for i in range(10)],
                       "phi": [0.60 + 0.01 * i for i in range(10)],
                       "inflation": [5.0 + 5 * i for i in range(10)], "drag_ratio": [0.0035],
                       "seeds": list(range(1, 11)), "n_seeds": 0}}
    (wf / "big.yaml").write_text(yaml.safe_dump(sweep))
    seconds = snakemake(wf, "-n", "--quiet", "rules", "--cores", "2", "--configfile", "big.yaml")
    return {"dag_runs": 10_000, "dag_packings": 1000, "dag_dry_run_s": seconds, "dag_target_s": 30}


AGGREGATE = """
import json, resource, sys, time
from pathlib import Path
from kappamap.phasemap import build_phase_map, build_summary, read_records, write_netcdf
paths = sorted(Path(sys.argv[1]).glob("*.json"))
t0 = time.perf_counter()
records = read_records(paths)
ds = build_phase_map(records)
write_netcdf(ds, Path(sys.argv[1]) / "phase_map.nc")
t1 = time.perf_counter()
summary = build_summary(records)
write_netcdf(summary, Path(sys.argv[1]) / "summary.nc")
t2 = time.perf_counter()
print(json.dumps({"records": len(paths), "phase_map_s": t1 - t0, "summary_s": t2 - t1, "total_s": t2 - t0,
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def aggregation_benchmark(work: Path, template: dict) -> dict:
    records = work / "records"
    records.mkdir()
    i = 0
    for k_n in [1000.0 * 2**a for a in range(10)]:
        for phi in [0.60 + 0.01 * b for b in range(10)]:
            for inflation in [5.0 + 5 * c for c in range(10)]:
                for seed in range(1, 11):
                    rec = json.loads(json.dumps(template))
                    rec["parameters"].update(k_n=k_n, phi=round(phi, 4), seed=seed)
                    rec["inflation"]["inflation_percent"] = inflation
                    (records / f"{i:05d}.json").write_text(json.dumps(rec))
                    i += 1
    proc = subprocess.run([sys.executable, "-c", AGGREGATE, str(records)], check=True, capture_output=True,
                          text=True)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    return {f"aggregate_{k}": v for k, v in result.items()} | {"aggregate_target_s": 60,
                                                               "aggregate_target_mib": 1024}


def throughput_benchmark(work: Path, n_atoms: int, seeds: int) -> dict:
    """Default-sweep points (k_n 2e5, phi 0.65 and 0.70, +10 % and +30 %) with 1 and 2 cores."""
    config = {"sweep": {"n_atoms": [n_atoms], "k_n": [200000.0], "phi": [0.65, 0.70], "inflation": [10.0, 30.0],
                        "drag_ratio": [0.0035], "seeds": list(range(1, seeds + 1)), "n_seeds": 0}}
    figures = {}
    for cores in (1, 2):
        wf = workflow_copy(work / f"cores{cores}")
        (wf / "bench.yaml").write_text(yaml.safe_dump(config))
        figures[cores] = snakemake(wf, "--cores", str(cores), "--configfile", "bench.yaml")
    runs = 2 * 2 * seeds
    return {"throughput_n_atoms": n_atoms, "throughput_runs": runs, "cores1_s": figures[1], "cores2_s": figures[2],
            "cores1_runs_per_min": 60 * runs / figures[1], "cores2_runs_per_min": 60 * runs / figures[2],
            "speedup_2_over_1": figures[1] / figures[2], "speedup_target": 1.85}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--only-throughput", action="store_true")
    parser.add_argument("--throughput-n", type=int, default=4000, help="spheres per packing (default sweep: 4000)")
    parser.add_argument("--throughput-seeds", type=int, default=2)
    parser.add_argument("--output", type=Path, default=OUT / "workflow.json")
    args = parser.parse_args()
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if not args.only_throughput:
            figures |= dag_benchmark(work)
            print(json.dumps(figures), flush=True)
            # one real record to copy: a tiny run
            tiny = workflow_copy(work / "tiny")
            shutil.copy(REPO / "tests" / "config" / "tiny.yaml", tiny / "tiny.yaml")
            snakemake(tiny, "--cores", "2", "--configfile", "tiny.yaml")
            template = json.loads(next((tiny / "results" / "runs").rglob("result.json")).read_text())
            figures |= aggregation_benchmark(work, template)
            print(json.dumps(figures), flush=True)
        if not args.skip_throughput:
            figures |= throughput_benchmark(work, args.throughput_n, args.throughput_seeds)
    for key, value in figures.items():
        print(f"{key:32s} {value:.4g}" if isinstance(value, float) else f"{key:32s} {value}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    args.output.write_text(json.dumps(previous | figures, indent=1) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
