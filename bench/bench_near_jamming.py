"""Cost of FIRE packings and inflations near jamming, to size the default sweep.

For each (N, k_n, phi, seed) it builds and relaxes one packing with the default
(FIRE) protocol and re-relaxes it after +10 % and +30 % inflations, through the
functions the workflow calls.  It reports FIRE iterations and LAMMPS loop seconds of
each relaxation, the compression's steps and seconds, the whole calls' wall seconds,
P/k_n, Z - 6 (no rattlers), the rattler fraction, convergence, LAMMPS's stop reason
and whether the packing is jammed (:func:`kappamap.simulate.jamming_check`).  Prints
a table and writes bench/results/near_jamming.json.  Serial; run it alone on the
machine (``uptime`` is recorded).

    python bench/bench_near_jamming.py [--n 2000 3000 4000] [--phi 0.625 0.63 0.64] [--resume]

The committed results were made in two chunks, the second with
``--n 2000 --phi 0.60 0.615 0.62 0.625 --seeds 1 2 3 --resume``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from kappamap.lammps import Launcher
from kappamap.simulate import PackParams, run_inflation, run_packing

OUT = Path(__file__).resolve().parent / "results"


def one_point(n: int, k_n: float, phi: float, seed: int, work: Path) -> dict:
    params = PackParams(n_atoms=n, k_n=k_n, phi=phi, drag_ratio=0.0035, seed=seed, protocol="fire")
    pack_dir = work / f"pack_{n}_{k_n:g}_{phi}_{seed}"
    t0 = time.perf_counter()
    record = run_packing(params, pack_dir, pack_dir / "log.lammps", launcher=Launcher())
    pack = record["pack"]
    row = {
        "n_atoms": n, "k_n": k_n, "phi": phi, "seed": seed,
        "compress_steps": pack["compress_steps"], "compress_loop_s": pack["compress_loop_seconds"],
        "pack_iterations": pack["steps"], "pack_relax_loop_s": pack["loop_seconds"],
        "pack_total_s": time.perf_counter() - t0,
        "pack_converged": pack["converged"], "pack_stop_reason": pack["stop_reason"],
        "jammed": pack.get("jammed"), "pressure_over_k_n": pack["pressure_over_k_n"],
        "excess_contact_number": pack["excess_contact_number"], "rattler_fraction": pack["rattler_fraction"],
    }
    total = row["pack_total_s"]
    for inflation in (10.0, 30.0):
        out = work / f"infl_{n}_{k_n:g}_{phi}_{seed}_{inflation}"
        t0 = time.perf_counter()
        infl = run_inflation(record, inflation, pack_dir, out, out / "log.lammps")["inflation"]
        key = f"infl{inflation:g}"
        row[f"{key}_iterations"] = infl["steps"]
        row[f"{key}_loop_s"] = infl["loop_seconds"]
        row[f"{key}_total_s"] = time.perf_counter() - t0
        row[f"{key}_converged"] = infl["converged"]
        row[f"{key}_stop_reason"] = infl["stop_reason"]
        total += row[f"{key}_total_s"]
    row["point_total_s"] = total
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[2000, 3000, 4000])
    parser.add_argument("--k-n", type=float, nargs="+", default=[2000.0, 2e5])
    parser.add_argument("--phi", type=float, nargs="+", default=[0.625, 0.63, 0.64])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--output", type=Path, default=OUT / "near_jamming.json")
    parser.add_argument("--resume", action="store_true",
                        help="keep the rows already in --output and measure only the missing ones")
    args = parser.parse_args()
    load_before = os.getloadavg()
    rows = []
    if args.resume and args.output.exists():
        rows = json.loads(args.output.read_text())["rows"]
    done = {(r["n_atoms"], r["k_n"], r["phi"], r["seed"]) for r in rows}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            for k_n in args.k_n:
                for phi in args.phi:
                    for seed in args.seeds:
                        if (n, k_n, phi, seed) in done:
                            continue
                        row = one_point(n, k_n, phi, seed, Path(tmp))
                        row["load_average_1min"] = os.getloadavg()[0]
                        rows.append(row)
                        print(json.dumps(row), flush=True)
                        args.output.parent.mkdir(parents=True, exist_ok=True)
                        args.output.write_text(json.dumps({
                            "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                            "load_average_at_start": load_before, "rows": rows}, indent=1) + "\n")
    header = ("N", "k_n", "phi", "seed", "compress steps/s", "pack it/s", "+10% it/s", "+30% it/s",
              "point s", "P/k_n", "Z-6", "jammed", "stop")
    print("\n" + " | ".join(header))
    for r in sorted(rows, key=lambda r: (r["n_atoms"], r["k_n"], r["phi"], r["seed"])):
        print(" | ".join([
            str(r["n_atoms"]), f"{r['k_n']:g}", f"{r['phi']:g}", str(r["seed"]),
            f"{r['compress_steps']} / {r['compress_loop_s']:.1f}",
            f"{r['pack_iterations']} / {r['pack_relax_loop_s']:.1f}",
            f"{r['infl10_iterations']} / {r['infl10_loop_s']:.1f}",
            f"{r['infl30_iterations']} / {r['infl30_loop_s']:.1f}", f"{r['point_total_s']:.1f}",
            f"{r['pressure_over_k_n']:.2e}", f"{r['excess_contact_number']:.3f}", str(r["jammed"]),
            r["pack_stop_reason"]]))
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
