"""The validation on new packings: does what was set on one set of seeds hold on another?

The error model's correction g (``kappamap.shellnoise``) was fitted on the 96 damped-MD
runs of ``validation/seed_scatter.yaml`` (master seed 2022), and the decision rules'
thresholds were chosen on the nulls of the same runs; the size study's rates at N = 2000,
5000, 10000 and 20000 rest on 8, 6, 4 and 6 seeds per point.  This script puts the same
measurements, made by the same validation scripts with the same options on new packings
of the same sweep, beside them:
the pooled seed variance over the stated variance and the per-seed pulls
(``seed_scatter.py --by-n``), the single-run and joint-fit rates on surrogates and on the
seed scatter (false anomalous on classical truth, power, coverage of the kappa interval,
the threshold scan, the median-centred diagnostic) and the real runs' classes
(``phase_map.nc``, ``phase_map_summary.nc``).  Nothing is refitted here; every number is
read from the sets' results files (two or more per size).

Run (writes validation/results/replica_n<N>.json, prints the table):

    .venv/bin/python validation/replica.py --n-atoms 4000     # or 2000, 5000, 10000, 20000, 42876

after the new runs' results files (``*replica_n<N>.json``) and their map (the folder in
:data:`SIZES`, under ``docs/results``) are made as ``validation/results/README.md`` lists.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibration_summary import KAPPAS, _seed_scatter, _surrogates  # noqa: E402
from threshold_by_n import size_rows  # noqa: E402
from common import command_line, git_commit, shown_path, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
DOCS = HERE.parent / "docs" / "results"

#: the files of each set: error model (seed_scatter --by-n), single-run surrogates (calibrate.py),
#: seed scatter of single runs and joint fits (coverage.py), joint surrogates (calibrate_joint.py),
#: the seed scatter with the median centre (coverage.py --centre median)
CALIBRATION_SET = {
    "error_model": "seed_scatter_by_n_with_n4000_damped.json",
    "single_surrogates": "calibration.json",
    "single_seed_scatter": "coverage_n4000.json",
    "joint_surrogates": "calibration_joint_n4000.json",
    "joint_seed_scatter": "coverage_seed_scatter_shellvar_n4000.json",
    "median_centre": "coverage_joint_median_n4000.json",
}


def replica_set(n_atoms: int, name: str = "replica") -> dict:
    """The new packings' files at one size (the options of the first set's, ``*_<name>_n<N>``)."""
    return {"error_model": f"seed_scatter_by_n_{name}_n{n_atoms}.json",
            "single_surrogates": f"calibration_{name}_n{n_atoms}.json",
            "single_seed_scatter": f"coverage_{name}_n{n_atoms}.json",
            "joint_surrogates": f"calibration_joint_{name}_n{n_atoms}.json",
            "joint_seed_scatter": f"coverage_{name}_n{n_atoms}.json",
            "median_centre": f"coverage_joint_median_{name}_n{n_atoms}.json"}


def size_study_set(n_atoms: int) -> dict:
    """The size study's files at one size (those its rates in the docs are read from)."""
    return {"error_model": "seed_scatter_by_n.json", "single_surrogates": f"calibration_n{n_atoms}.json",
            "single_seed_scatter": f"coverage_joint_n{n_atoms}.json",
            "joint_surrogates": f"calibration_joint_n{n_atoms}.json",
            "joint_seed_scatter": f"coverage_joint_n{n_atoms}.json",
            "median_centre": f"coverage_joint_median_n{n_atoms}.json"}


#: per size: (label, files, map folder) of the set the rules were set on, then of the new packings
SIZES = {
    2000: (("size study (seeds 1-8)", size_study_set(2000), "size-scaling"),
           ("new packings (seeds 101-108)", replica_set(2000), "size-n2000-replica")),
    4000: (("calibration set (master seed 2022)", CALIBRATION_SET, "seed-scatter-n4000"),
           ("new packings (master seed 2026)", replica_set(4000), "seed-scatter-n4000-replica")),
    5000: (("size study (seeds 1-6)", size_study_set(5000), "size-scaling"),
           ("new packings (seeds 101-108)", replica_set(5000), "size-n5000-replica"),
           ("new packings, second set (seeds 201-208)", replica_set(5000, "replica2"), "size-n5000-replica2")),
    10000: (("size study (seeds 1-4)", size_study_set(10000), "size-scaling"),
            ("new packings (seeds 101-108)", replica_set(10000), "size-n10000-replica")),
    20000: (("size study (seeds 1-6)", size_study_set(20000), "size-scaling"),
            ("new packings (seeds 101-108)", replica_set(20000), "size-n20000-replica")),
    # the paper's size: the new packings of each case are a set of their own (run apart)
    42876: (("size study (seeds 1-8 of both cases)", size_study_set(42876), "size-scaling"),
            ("new packings, soft case (seeds 101-108)", replica_set(42876), "size-n42876-replica"),
            ("new packings, stiff case (seeds 101-108)", replica_set(42876, "stiff_replica"),
             "size-n42876-stiff-replica")),
}
REPLICA_SET = replica_set(4000)
WALL_EXCLUSION = "1.4"


def error_model(d: dict, n_atoms: str = "4000") -> dict:
    """Pooled seed variance / stated variance (all shells and by region) and the per-seed pulls at one N."""
    w = d["by_wall_exclusion"][WALL_EXCLUSION]
    per_n = w["per_n"][n_atoms]

    def ratio(e: dict) -> dict:
        return {k: e[k] for k in ("ratio", "dof", "sampling_error", "jackknife_error")}

    def pulls(e: dict) -> dict:
        return {k: e[k] for k in ("runs", "mean", "median", "max", "above_2", "mean_jackknife_error")}

    return {"ratio_all_shells": ratio(per_n["all"]),
            "ratio_by_region": {k: ratio(v) for k, v in per_n["by_region"].items()},
            "seed_pulls": pulls(w["seed_pull_summary"][n_atoms]),
            "seed_pulls_projected": pulls(w["seed_pull_summary_projected"][n_atoms])}


def rates(files: dict, results: Path = RESULTS, n_atoms: int = 4000) -> dict:
    """Every measurement of one set of results files (names as in :data:`CALIBRATION_SET`)."""
    # each file read once (several keys name the same file; some are megabytes)
    parsed = {name: json.loads((results / name).read_text()) for name in set(files.values())}

    def load(key: str) -> dict:
        return parsed[files[key]]

    single_seed, joint_seed = load("single_seed_scatter"), load("joint_seed_scatter")
    out = {"error_model": error_model(load("error_model"), str(n_atoms)),
           "single_run": {"surrogates": _surrogates(load("single_surrogates")),
                          "seed_scatter": _seed_scatter(single_seed["seed_scatter_single"])},
           "joint_fit": {"surrogates": _surrogates(load("joint_surrogates")),
                         "seed_scatter": _seed_scatter(joint_seed["seed_scatter_joint"])},
           "files": dict(files),
           "commits": {k: load(k).get("commit") for k in files}}
    subsets = joint_seed.get("seed_scatter_joint_subsets") or {}
    out["joint_fit"]["seed_scatter_subsets"] = {k: _seed_scatter(v) for k, v in subsets.items()
                                                if "classical" in v}  # (no subsets larger than a point)
    # the diagnostic of borrowed false calls: each seed's deviation from the median of the others
    median = load("median_centre")
    out["median_centre"] = {"single_run": _seed_scatter(median["seed_scatter_single"]),
                            "joint_fit": _seed_scatter(median["seed_scatter_joint"])}
    # the single-run threshold scan on both nulls (seed-scatter counts only where the file keeps its fits)
    scan = size_rows(load("single_surrogates"), single_seed)
    out["single_run"]["threshold_scan"] = [
        {k: r[k] for k in ("delta_bic_threshold", "surrogates_false_anomalous", "seed_scatter_false_anomalous_count",
                           "seed_scatter_nulls")} for r in scan["scan"]]
    # (older coverage files lack the breakdown; the joint one has it, from the same single-run nulls)
    out["single_run"]["seed_scatter_false_anomalous_by_point"] = {
        k: v for k, v in joint_seed["seed_scatter_single_false_anomalous_by_point"].items() if v}
    return out


def _classes(da: xr.DataArray) -> dict:
    """Counts of each class of a CF flag variable (``flag_values`` / ``flag_meanings``), NaN left out."""
    meanings = dict(zip(np.asarray(da.attrs["flag_values"]).tolist(), da.attrs["flag_meanings"].split()))
    values = da.to_numpy().ravel()
    values = values[np.isfinite(values)].astype(int)
    return {meanings[v]: int(np.sum(values == v)) for v in sorted(meanings)}


def real_classes(sweep_dir: Path, n_atoms: int = 4000) -> dict:
    """Classes of the real runs (``phase_map.nc``) and of the points' joint fits (``phase_map_summary.nc``) at one N."""
    with xr.open_dataset(sweep_dir / "phase_map_summary.nc") as all_summary, \
            xr.open_dataset(sweep_dir / "phase_map.nc") as all_runs:
        summary, runs = (d.sel(n_atoms=[n_atoms]) for d in (all_summary, all_runs))
        dbic = summary["delta_bic"].to_numpy().ravel()
        dbic = dbic[np.isfinite(dbic)]
        return {"joint_fits": _classes(summary["response"]),
                "joint_delta_bic_range": [float(dbic.min()), float(dbic.max())] if dbic.size else None,
                "single_runs": _classes(runs["response"])}


def _fmt(c: dict) -> str:
    return f"{c['count']}/{c['n']} = {100 * c['count'] / c['n']:.1f} %" if c["n"] else "-"


def table(sets: dict) -> list[str]:
    lines = []
    for name, s in sets.items():
        em = s["error_model"]
        lines.append(f"== {name}")
        a = em["ratio_all_shells"]
        lines.append(f"  seed var / stated var, all shells: {a['ratio']:.2f} +- {a['jackknife_error']:.2f} "
                     f"({a['dof']:.0f} dof); by region: " + ", ".join(
                         f"{k} {v['ratio']:.2f}" for k, v in em["ratio_by_region"].items()))
        lines.append(f"  per-seed pulls: mean {em['seed_pulls']['mean']:.2f}, projected "
                     f"{em['seed_pulls_projected']['mean']:.2f} +- {em['seed_pulls_projected']['mean_jackknife_error']:.2f}")
        for rule in ("single_run", "joint_fit"):
            for null in ("surrogates", "seed_scatter"):
                r = s[rule][null]
                lines.append(f"  {rule} {null}: false anomalous {_fmt(r['false_anomalous'])}; power "
                             + " / ".join(_fmt(r["power"][k]) for k in KAPPAS) + "; coverage "
                             + " / ".join(f"{r['coverage'][k]['count'] / r['coverage'][k]['n']:.2f}"
                                          for k in KAPPAS))
            for k, r in s[rule].get("seed_scatter_subsets", {}).items():
                lines.append(f"  {rule} seed scatter, {k} seeds: false anomalous {_fmt(r['false_anomalous'])}")
        for rule in ("single_run", "joint_fit"):
            lines.append(f"  {rule} seed scatter, median centre: false anomalous "
                         f"{_fmt(s['median_centre'][rule]['false_anomalous'])}")
        lines.append("  single-run threshold scan (delta_bic > t: surrogates, seed scatter): " + ", ".join(
            f"{r['delta_bic_threshold']:g}: {100 * r['surrogates_false_anomalous']:.1f} %, "
            f"{'-' if r['seed_scatter_false_anomalous_count'] is None else r['seed_scatter_false_anomalous_count']}"
            f"/{r['seed_scatter_nulls']}" for r in s["single_run"]["threshold_scan"]))
        lines.append(f"  single-run seed-scatter false calls by point: {s['single_run']['seed_scatter_false_anomalous_by_point']}")
        if "real" in s:
            lines.append(f"  real runs: {s['real']}")
    return lines


def build(n_atoms: int, results: Path = RESULTS, docs: Path = DOCS) -> dict:
    """Every set of one size, as the results file holds them."""
    return {label: {**rates(files, results, n_atoms), "real": real_classes(docs / folder, n_atoms),
                    "map": shown_path(docs / folder)}
            for label, files, folder in SIZES[n_atoms]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-atoms", type=int, choices=sorted(SIZES), default=4000)
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder of both sets' results files")
    ap.add_argument("--out", default=str(RESULTS / "replica_n{n_atoms}.json"))
    args = ap.parse_args(argv)
    out = Path(args.out.format(n_atoms=args.n_atoms))
    sets = build(args.n_atoms, args.results)
    print("\n".join(table(sets)))
    write_results(out, {"command": command_line(__file__, argv), "commit": git_commit(), "n_atoms": args.n_atoms,
                        "units": "ratios, pulls, delta_bic dimensionless; counts of fits",
                        "sets": sets})
    print(f"wrote {shown_path(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
