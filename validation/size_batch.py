"""Aggregates of the size study's finished runs (docs/size-scaling.md), batch by batch.

Reads the ``result.json`` of every run of the configured sweep that has finished, and
writes into OUT: ``phase_map.nc``, ``phase_map_summary.nc``, ``size_scaling.nc`` and its
figure (with at least 3 sizes), ``cost.json`` (the cost table: LAMMPS seconds and
iterations per packing and per inflation, by N and case) and ``provenance.json``.

    python validation/size_batch.py --configfile config/size.yaml --out docs/results/size-scaling
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import time
import sys
from pathlib import Path


from common import command_line, REPO, clean, git_commit

from kappamap.config import load_config
from kappamap.phasemap import build_phase_map, build_summary, fit_options, read_records, write_netcdf
from kappamap.sizescaling import MIN_SIZES, plot_size_scaling, size_scaling
from kappamap.sweep import protocol_id, read_extra_points, run_table


def cost_table(phase_map) -> list[dict]:
    """Per (N, k_n, phi): packings, LAMMPS seconds and iterations per packing and per inflation."""
    cols = ["pack_seconds", "pack_steps", "seconds", "steps", "pressure_over_k_n", "converged",
            "pack_final_max_force", "r_out"]
    df = phase_map[cols].to_dataframe().dropna(subset=["pack_seconds"]).reset_index()
    rows = []
    for (n, k, phi), g in df.groupby(["n_atoms", "k_n", "phi"]):
        packs = g.drop_duplicates("seed")
        rows.append({
            "n_atoms": int(n), "k_n": float(k), "phi": float(phi), "packings": len(packs), "runs": len(g),
            "pack_seconds_median": float(packs.pack_seconds.median()),
            "pack_seconds_max": float(packs.pack_seconds.max()),
            "pack_iterations_median": float(packs.pack_steps.median()),
            "inflate_seconds_median": {f"{i:g}": float(h.seconds.median()) for i, h in g.groupby("inflation")},
            "inflate_iterations_median": {f"{i:g}": float(h.steps.median()) for i, h in g.groupby("inflation")},
            "converged_fraction": float((g.converged == 1).mean()),
            "pack_final_max_force_max": float(packs.pack_final_max_force.max()),
            "pressure_over_k_n_mean": float(packs.pressure_over_k_n.mean()),
            "pressure_over_k_n_std": float(packs.pressure_over_k_n.std(ddof=1)) if len(packs) > 1 else None,
            "r_out": float(packs.r_out.mean()),
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configfile", nargs="+", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--curves", choices=("fixed-phi", "fixed-pressure"), default=None,
                        help="what a size curve holds fixed (kappamap.sizescaling.CURVES); "
                             "default: config size_scaling.curves, as the workflow's rule")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    config = load_config(args.configfile, base=REPO / "config" / "config.yaml")
    runs = run_table(config["sweep"], read_extra_points(REPO / config["extra_points"]))
    root = REPO / "results" / "runs" / f"protocol~{protocol_id(config['simulation'])}"
    done = [root / run_id / "result.json" for run_id in runs.index if (root / run_id / "result.json").exists()]
    if not done:
        print("no finished runs", file=sys.stderr)
        return 1
    records = read_records(done)
    for record in records:  # paths relative to the clone, not to this machine
        record["run_dir"] = str(Path(record["run_dir"]).relative_to(REPO))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    phase_map = build_phase_map(records, config=config)
    summary = build_summary(records, fit_options=fit_options(config.get("analysis")))
    write_netcdf(phase_map, out / "phase_map.nc")
    write_netcdf(summary, out / "phase_map_summary.nc")
    sizes = sorted({int(r["parameters"]["n_atoms"]) for r in records})
    if len(sizes) >= MIN_SIZES:
        scaling = size_scaling(summary, curves=args.curves or config["size_scaling"]["curves"])
        write_netcdf(scaling, out / "size_scaling.nc")
        plot_size_scaling(scaling, str(out / "size_scaling"), formats=("png",))
    cost = cost_table(phase_map)
    (out / "cost.json").write_text(json.dumps(clean(cost), indent=1) + "\n")
    missing = sorted(set(runs.index) - {str(p.parent.relative_to(root)) for p in done})
    provenance = {
        "command": command_line(__file__, argv),
        "commit": git_commit(), "configfiles": args.configfile, "protocol": root.name,
        "runs_done": len(done), "runs_configured": len(runs), "sizes_done": sizes,
        "missing_runs": missing, "python": platform.python_version(),
        "lammps_version": phase_map.attrs.get("lammps_version"),
        "analysis_seconds": time.perf_counter() - start,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    (out / "provenance.json").write_text(json.dumps(clean(provenance), indent=1) + "\n")
    for row in cost:
        print(json.dumps(clean(row)))
    print(f"{len(done)} of {len(runs)} runs; sizes {sizes}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
