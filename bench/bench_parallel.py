"""Steps per second of the re-relaxation at the paper's size for 1 and 2 MPI ranks and OPENMP.

Runs ``inflate.in`` with damped MD for a fixed number of steps (a convergence tolerance that
cannot be met) on a relaxed N = 42876 packing: serial, ``mpirun -np 2``, and
``-sf omp`` with 2 threads.  The packing is the paper-scale one of the
workflow if it exists (results/runs/.../n_atoms~42876/...), else one is built.
Prints the figures and writes bench/results/parallel.json.

    python bench/bench_parallel.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from kappamap.lammps import Launcher
from kappamap.simulate import PackParams, run_inflation, run_packing

REPO = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results"


def find_packing() -> Path | None:
    found = sorted(REPO.glob("results/runs/*/n_atoms~42876/*/*/*/*/pack/pack.json"))
    return found[0].parent if found else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--output", type=Path, default=OUT / "parallel.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        pack_dir = find_packing()
        if pack_dir is None:
            pack_dir = work / "pack"
            run_packing(PackParams(n_atoms=42876, k_n=2e5, phi=0.70, drag_ratio=0.0035, seed=1), pack_dir,
                        pack_dir / "log.lammps", launcher=Launcher(ranks=2, mpi="mpirun"))
        record = json.loads((pack_dir / "pack.json").read_text())
        # damped MD with a tolerance that is never met: exactly --steps steps
        record["parameters"] = {**record["parameters"], "force_tolerance": 1e-300, "ke_tolerance": 1e-300,
                                "protocol": "damped-md"}
        rows = []
        for name, launcher in [("1 rank", Launcher()), ("2 MPI ranks", Launcher(ranks=2, mpi="mpirun")),
                               ("1 rank x 2 OpenMP threads", Launcher(omp_threads=2))]:
            out = work / name.replace(" ", "_")
            result = run_inflation(record, 30.0, pack_dir, out, out / "log.lammps", launcher=launcher,
                                   max_steps=args.steps)
            infl = result["inflation"]
            rows.append({"launcher": name, "n_atoms": record["parameters"]["n_atoms"],
                         "k_n": record["parameters"]["k_n"], "phi": record["parameters"]["phi"],
                         "steps": infl["steps"], "loop_s": infl["loop_seconds"],
                         "steps_per_s": infl["steps"] / infl["loop_seconds"],
                         "matom_steps_per_s": infl["steps"] * record["parameters"]["n_atoms"]
                         / infl["loop_seconds"] / 1e6})
            print(json.dumps(rows[-1]), flush=True)
    base = rows[0]["steps_per_s"]
    for r in rows:
        r["speedup"] = r["steps_per_s"] / base
        print(f"{r['launcher']:28s} {r['steps_per_s']:8.1f} steps/s  {r['matom_steps_per_s']:5.2f} M atom-steps/s"
              f"  x{r['speedup']:.2f}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(rows, indent=1) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
