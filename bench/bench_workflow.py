"""Benchmark of the workflow layer.

1. DAG of a 10^4-run sweep: wall time of ``snakemake -n`` (target <= 30 s), median
   of 3, beside the same DAG shape built from bare shell rules (Snakemake's own
   cost per job) and a one-job workflow (the fixed start-up of a ``snakemake``
   call: imports, plugin registration).  ``--only-dag`` runs this part alone.
2. Aggregation of 10^4 per-run records into the phase map and the seed
   ensembles: wall time and peak memory (target <= 60 s, <= 1 GiB). The records
   are synthetic copies of one real record from a tiny run, with their
   coordinates changed.
3. Throughput of the whole default sweep (config/config.yaml, about 30 min) with
   --cores 2 against --cores 1 (target >= 1.85x); --throughput-subset times only
   its k_n = 2e5 points.

Prints the figures and writes bench/results/workflow.json.

    python bench/bench_workflow.py [--only-dag | --skip-throughput | --only-throughput] [--throughput-subset]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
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


BIG_SWEEP = {"sweep": {"n_atoms": [500], "k_n": [1000.0 * 2**i for i in range(10)],
                       "phi": [round(0.60 + 0.01 * i, 2) for i in range(10)],
                       "inflation": [5.0 + 5 * i for i in range(10)], "drag_ratio": [0.0035],
                       "seeds": list(range(1, 11)), "n_seeds": 0}}

# The same DAG shape (1000 packings -> 10^4 inflations -> 10^4 analyses -> 1 target) with
# bare shell rules: what Snakemake itself costs per job, whatever the rules carry.
BARE_SNAKEFILE = """
PACKS = [f"p{i}" for i in range(1000)]
INFLATIONS = [f"i{j}" for j in range(10)]
rule all:
    input: expand("r/{p}/{i}/result.json", p=PACKS, i=INFLATIONS)
rule pack:
    output: "r/{p}/pack.data"
    shell: "touch {output}"
rule inflate:
    input: "r/{p}/pack.data"
    output: "r/{p}/{i}/run.json"
    shell: "touch {output}"
rule analyse:
    input: "r/{p}/{i}/run.json"
    output: "r/{p}/{i}/result.json"
    shell: "touch {output}"
"""


# One job: the fixed cost of a ``snakemake`` call (imports, executor plugins) without a DAG to speak of.
ONE_JOB_SNAKEFILE = """
rule one:
    output: "one.txt"
    shell: "touch {output}"
"""


def dag_benchmark(work: Path, repeats: int = 3) -> dict:
    """``snakemake -n`` of a 10^4-run sweep, of a bare workflow with the same jobs and of a
    one-job workflow (median of ``repeats``, interleaved), with the load average before and after."""
    wf = workflow_copy(work / "dag")
    (wf / "big.yaml").write_text(yaml.safe_dump(BIG_SWEEP))
    bare, one = work / "bare", work / "one"
    for path, text in ((bare, BARE_SNAKEFILE), (one, ONE_JOB_SNAKEFILE)):
        path.mkdir()
        (path / "Snakefile").write_text(text)
    load_before = list(os.getloadavg())
    ours, floor, startup = [], [], []
    for _ in range(repeats):
        ours.append(snakemake(wf, "-n", "--quiet", "rules", "--cores", "2", "--configfile", "big.yaml"))
        floor.append(snakemake(bare, "-n", "--quiet", "rules", "--cores", "2"))
        startup.append(snakemake(one, "-n", "--quiet", "rules", "--cores", "2"))
    return {"dag_runs": 10_000, "dag_packings": 1000, "dag_jobs": 21_003,
            "dag_dry_run_s": statistics.median(ours), "dag_dry_run_all_s": ours,
            "dag_bare_jobs": 21_001, "dag_bare_dry_run_s": statistics.median(floor), "dag_bare_dry_run_all_s": floor,
            "dag_ratio_to_bare": statistics.median(ours) / statistics.median(floor),
            "dag_startup_s": statistics.median(startup), "dag_startup_all_s": startup,
            "dag_target_s": 30, "dag_target_ratio_to_bare": 1.5,
            "dag_load_average_before": load_before, "dag_load_average_after": list(os.getloadavg())}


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


def throughput_benchmark(work: Path, subset: bool, n_atoms: int, seeds: int) -> dict:
    """The same points with --cores 1 and --cores 2: the whole default sweep (config/config.yaml), or with
    ``subset`` only its k_n = 2e5 points (phi 0.65 and 0.70, +10 % and +30 %) with ``seeds`` seeds."""
    from kappamap.sweep import read_extra_points, run_table

    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    args: tuple[str, ...] = ()
    if subset:
        config["sweep"] |= {"n_atoms": [n_atoms], "k_n": [200000.0], "phi": [0.65, 0.70],
                            "inflation": [10.0, 30.0], "seeds": list(range(1, seeds + 1)), "n_seeds": 0}
        args = ("--configfile", "bench.yaml")
    extra = read_extra_points(REPO / config["extra_points"]) if config.get("extra_points") else None
    runs = len(run_table(config["sweep"], extra))
    figures = {}
    for cores in (1, 2):
        wf = workflow_copy(work / f"cores{cores}")
        if subset:
            (wf / "bench.yaml").write_text(yaml.safe_dump({"sweep": config["sweep"]}))
        figures[cores] = snakemake(wf, "--cores", str(cores), *args)
    return {"throughput_sweep": "k_n = 2e5 subset" if subset else "default sweep (config/config.yaml)",
            "throughput_n_atoms": config["sweep"]["n_atoms"], "throughput_runs": runs,
            "cores1_s": figures[1], "cores2_s": figures[2],
            "cores1_runs_per_min": 60 * runs / figures[1], "cores2_runs_per_min": 60 * runs / figures[2],
            "speedup_2_over_1": figures[1] / figures[2], "speedup_target": 1.85}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only-dag", action="store_true", help="only the DAG part (about 4 min)")
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--only-throughput", action="store_true")
    parser.add_argument("--throughput-subset", action="store_true",
                        help="time only the k_n = 2e5 points of the default sweep (about 3 min instead of 30)")
    parser.add_argument("--throughput-n", type=int, default=4000, help="spheres per packing of the subset")
    parser.add_argument("--throughput-seeds", type=int, default=2, help="seeds of the subset")
    parser.add_argument("--output", type=Path, default=OUT / "workflow.json")
    args = parser.parse_args()
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if not args.only_throughput:
            figures |= dag_benchmark(work)
            print(json.dumps(figures), flush=True)
        if not (args.only_throughput or args.only_dag):
            # one real record to copy: a tiny run
            tiny = workflow_copy(work / "tiny")
            shutil.copy(REPO / "tests" / "config" / "tiny.yaml", tiny / "tiny.yaml")
            snakemake(tiny, "--cores", "2", "--configfile", "tiny.yaml")
            template = json.loads(next((tiny / "results" / "runs").rglob("result.json")).read_text())
            figures |= aggregation_benchmark(work, template)
            print(json.dumps(figures), flush=True)
        if not (args.skip_throughput or args.only_dag):
            figures |= throughput_benchmark(work, args.throughput_subset, args.throughput_n, args.throughput_seeds)
    for key, value in figures.items():
        print(f"{key:32s} {value:.4g}" if isinstance(value, float) else f"{key:32s} {value}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    args.output.write_text(json.dumps(previous | figures, indent=1) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
