"""Benchmark of the simulation stage: steps and seconds per packing and per inflation.

For each (N, k_n, phi) it builds and relaxes one packing and re-relaxes it after
+10 % and +30 % inflations, through the same functions the workflow calls, and
reports steps, LAMMPS loop seconds, the whole call's seconds (start-up, I/O,
contact analysis included) and the share of the time spent in the LAMMPS run
loop.  Then 1 versus 2 MPI ranks for the largest N.  Prints a table and writes
bench/results/simulation.json.

    python bench/bench_simulation.py [--n 2000 5000] [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from kappamap.lammps import Launcher
from kappamap.simulate import PackParams, run_inflation, run_packing

OUT = Path(__file__).resolve().parent / "results"


def one_point(n: int, k_n: float, phi: float, seed: int, work: Path, launcher: Launcher,
              protocol: str = "damped-md") -> dict:
    params = PackParams(n_atoms=n, k_n=k_n, phi=phi, drag_ratio=0.0035, seed=seed, protocol=protocol)
    pack_dir = work / f"pack_{n}_{k_n:g}_{phi}_{launcher.ranks}"
    t0 = time.perf_counter()
    record = run_packing(params, pack_dir, pack_dir / "log.lammps", launcher=launcher)
    pack_seconds = time.perf_counter() - t0
    pack = record["pack"]
    row = {
        "n_atoms": n, "k_n": k_n, "phi": phi, "ranks": launcher.ranks, "dt": record["derived"]["dt"],
        "pack_steps": pack["compress_steps"] + pack["steps"], "pack_loop_s": pack["lammps_loop_seconds"],
        "pack_total_s": pack_seconds, "pack_converged": pack["converged"],
        "contact_number": pack["contact_number"], "pressure_over_k_n": pack["pressure_wall"] / k_n,
        "pressure_ratio": pack["pressure_ratio"],
    }
    loop, total = pack["lammps_loop_seconds"], pack_seconds
    for inflation in (10.0, 30.0):
        out = work / f"infl_{n}_{k_n:g}_{phi}_{inflation}_{launcher.ranks}"
        t0 = time.perf_counter()
        result = run_inflation(record, inflation, pack_dir, out, out / "log.lammps", launcher=launcher)
        seconds = time.perf_counter() - t0
        infl = result["inflation"]
        key = f"infl{inflation:g}"
        row[f"{key}_steps"] = infl["steps"]
        row[f"{key}_loop_s"] = infl["lammps_loop_seconds"]
        row[f"{key}_total_s"] = seconds
        row[f"{key}_converged"] = infl["converged"]
        loop += infl["lammps_loop_seconds"]
        total += seconds
    row["point_total_s"] = total
    row["loop_share"] = loop / total
    row["atom_steps_per_s"] = n * (row["pack_steps"] + row["infl10_steps"] + row["infl30_steps"]) / loop
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[2000, 5000])
    parser.add_argument("--k-n", type=float, nargs="+", default=[2000.0, 2e5])
    parser.add_argument("--phi", type=float, nargs="+", default=[0.65, 0.70])
    parser.add_argument("--mpi-k-n", type=float, default=2000.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--protocol", choices=["damped-md", "fire"], default="damped-md",
                        help="relaxation protocol (bench/bench_protocols.py compares the two)")
    parser.add_argument("--no-mpi", action="store_true")
    parser.add_argument("--output", type=Path, default=OUT / "simulation.json")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for n in args.n:
            for k_n in args.k_n:
                for phi in args.phi:
                    rows.append(one_point(n, k_n, phi, args.seed, work, Launcher(), args.protocol))
                    print(json.dumps(rows[-1]), flush=True)
        if not args.no_mpi:
            n = max(args.n)
            rows.append(one_point(n, args.mpi_k_n, 0.65, args.seed, work, Launcher(ranks=2, mpi="mpirun"),
                                  args.protocol))
            print(json.dumps(rows[-1]), flush=True)
    header = ("N", "k_n", "phi", "ranks", "dt", "pack steps/s", "+10% steps/s", "+30% steps/s",
              "point s", "loop share", "Matom-steps/s", "conv")
    print("\n" + " | ".join(header))
    for r in rows:
        conv = r["pack_converged"] and r["infl10_converged"] and r["infl30_converged"]
        print(" | ".join([
            str(r["n_atoms"]), f"{r['k_n']:g}", f"{r['phi']:g}", str(r["ranks"]), f"{r['dt']:.4g}",
            f"{r['pack_steps']} / {r['pack_loop_s']:.1f}", f"{r['infl10_steps']} / {r['infl10_loop_s']:.1f}",
            f"{r['infl30_steps']} / {r['infl30_loop_s']:.1f}", f"{r['point_total_s']:.1f}",
            f"{100 * r['loop_share']:.1f} %", f"{r['atom_steps_per_s'] / 1e6:.2f}", str(conv)]))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                       "rows": rows}, indent=1) + "\n")
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
