"""FIRE against damped MD on the same model, from the same compressed state.

Parts (each merges its results into bench/results/protocols.json):

- ``placement``: CPU seconds of the random start (kappamap.placement) against N,
  beside LAMMPS's ``create_atoms random ... overlap`` for N <= 10000.
- ``driver``: start-up and MD loop speed of the ``lmp`` binary against the LAMMPS
  Python module that kappamap.driver uses.
- ``n5000``: N = 5000, k_n = 2000, phi = 0.65 and 0.647, seeds 1..3: packing and
  the +10 % / +30 % inflations, each relaxed by both protocols.  Serial runs
  compress identically, so both protocols start from the same compressed state.
- ``big``: N = 42876, k_n = 2000, phi = 0.647, FIRE, 2 MPI ranks (packing only).
- ``dependence``: N = 3000, k_n = 2000, phi = 0.65, a few seeds; one FIRE packing
  each, whose +10 % and +30 % inflations are relaxed by both protocols; kappa,
  class (kappamap.fit), contacts changed and D2min of each.
- ``phij``: P/k_n against phi near jamming (FIRE, N = 2000, a few seeds) and a fit
  P/k_n = A (phi - phi_J)^alpha.

Every row reports steps, LAMMPS loop seconds (wall clock), the CPU seconds of the
LAMMPS process (user + system; less sensitive to a loaded machine; the packing's
include the compression), atom-steps per second, the final
static max force (lj force), P/k_n and Z (both dimensionless), and the load
(``uptime``) when it ran.

    python bench/bench_protocols.py PART [--seeds 1 2 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from kappamap.lammps import Launcher
from kappamap.simulate import PackParams, run_inflation, run_packing

OUT = Path(__file__).resolve().parent / "results" / "protocols.json"
PROTOCOLS = ("damped-md", "fire")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def child_cpu_seconds() -> float:
    """CPU seconds (user + system) of finished child processes: LAMMPS, independent of the load."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def stage_row(stage: dict, n: int) -> dict:
    steps, loop = stage["steps"], stage["loop_seconds"]
    return {"steps": steps, "loop_s": loop, "atom_steps_per_s": n * steps / loop if loop > 0 else None,
            "static_max_force": stage["final_max_force"], "converged": stage["converged"],
            "stop_reason": stage["stop_reason"], "pressure_over_k_n": stage["pressure_over_k_n"],
            "contact_number": stage["contact_number"], "healthy": stage["healthy"]}


def merge(key: str, value) -> None:
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[key] = value
    data["machine"] = {"cpu_count": os.cpu_count(), "platform": platform.platform()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1) + "\n")


def create_atoms_seconds(n: int, r_start: float, seed: int) -> float:
    """Seconds of the former placement: LAMMPS ``create_atoms random ... overlap`` (large, then small)."""
    from kappamap.driver import load_mpi_library
    from kappamap.geometry import species_counts

    load_mpi_library()
    from lammps import lammps

    n_small, n_large = species_counts(n)
    half = r_start + 2.0
    lmp = lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"])
    for c in ["units lj", "atom_style sphere", "boundary f f f",
              f"region box block {-half} {half} {-half} {half} {-half} {half}", "create_box 2 box",
              "create_atoms 1 single 0 0 0", f"region fill sphere 0 0 0 {r_start - 0.75} side in"]:
        lmp.command(c)
    t0 = time.process_time()
    lmp.command(f"create_atoms 2 random {n_large} {seed} fill overlap 1.4 maxtry 1000")
    lmp.command(f"create_atoms 1 random {n_small - 1} {seed + 7919} fill overlap 1.2 maxtry 1000")
    seconds = time.process_time() - t0
    placed = lmp.get_natoms()
    lmp.close()
    return seconds, placed


def part_placement(args) -> None:
    from kappamap.placement import random_placement

    rows = []
    for n in (2500, 5000, 10000, 20000, 42876, 100000):
        p = PackParams(n_atoms=n, k_n=2000.0, phi=0.647, drag_ratio=0.0035, seed=1)
        t0 = time.process_time()
        random_placement(n, p.r_start, p.seed)
        seconds = time.process_time() - t0
        row = {"n_atoms": n, "cell_list_cpu_s": seconds, "cell_list_us_per_sphere": 1e6 * seconds / n, "load": load()}
        if n <= 10000:
            row["create_atoms_cpu_s"], row["create_atoms_placed"] = create_atoms_seconds(n, p.r_start, p.seed)
        rows.append(row)
        print(row, flush=True)
    merge("placement", rows)


def part_driver(args) -> None:
    """The lmp binary against the LAMMPS Python module (kappamap.driver): start-up and MD loop speed."""
    import subprocess
    import sys

    from kappamap.lammps import lammps_environment, parse_log
    from kappamap.placement import random_placement, write_start_data
    from kappamap.simulate import TEMPLATES
    import lammps as lammps_package

    binary = Path(lammps_package.__file__).parent / "lmp"
    env = lammps_environment()
    env["OMP_NUM_THREADS"] = "1"
    n = 5000
    p = PackParams(n_atoms=n, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=1)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        positions, radii = random_placement(n, p.r_start, 1)
        write_start_data(tmp / "start.data", positions, radii, p.r_start + 2.0)
        (tmp / "empty.in").write_text("units lj\n")
        (tmp / "md.in").write_text(
            f"include {TEMPLATES}/pack.in\nprint \"kappamap-stage: md\"\nrun 2000\n")
        variables = {"data": tmp / "start.data", "r_start": p.r_start, "r_out": p.r_out, "k_n": 2000.0,
                     "gamma_n": 500.0, "gamma_drag": p.gamma_drag, "dt": p.dt, "thermo_every": 1000,
                     "compress_time": 5.0, "kappamap_dir": TEMPLATES}
        var_args = [a for k, v in variables.items() for a in ("-var", k, str(v))]
        for name, cmd in [
            ("binary", lambda s, log: [str(binary), "-in", str(s), "-log", str(log), "-screen", "none", "-nocite", *var_args]),
            ("python module", lambda s, log: [sys.executable, "-m", "kappamap.driver", "--log", str(log),
                                              "--expect-atoms", str(n if s.name == "md.in" else 0), "--r-out",
                                              str(p.r_out), "--k-n", "2000.0", *var_args, str(s)]),
        ]:
            starts = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run(cmd(tmp / "empty.in", tmp / "e.log"), env=env, check=True, capture_output=True)
                starts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            subprocess.run(cmd(tmp / "md.in", tmp / "md.log"), env=env, check=True, capture_output=True)
            wall = time.perf_counter() - t0
            _, stages = parse_log((tmp / "md.log").read_text())
            rows[name] = {"start_s_median": float(np.median(starts)), "md_steps": stages["md"].steps,
                          "md_loop_s": stages["md"].loop_seconds,
                          "md_atom_steps_per_s": n * stages["md"].steps / stages["md"].loop_seconds,
                          "md_process_wall_s": wall, "load": load()}
            print(name, rows[name], flush=True)
    merge("driver", rows)


def part_n5000(args) -> None:
    phis = args.phis or [0.65, 0.647]
    key = "n5000" if args.phis is None else "n5000_phi" + "_".join(f"{phi:g}" for phi in phis)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for phi in phis:
            for seed in args.seeds:
                for protocol in PROTOCOLS:
                    p = PackParams(n_atoms=5000, k_n=2000.0, phi=phi, drag_ratio=0.0035, seed=seed,
                                   protocol=protocol)
                    work = Path(tmp) / f"{phi}_{seed}_{protocol}"
                    row = {"n_atoms": 5000, "k_n": 2000.0, "phi": phi, "seed": seed, "protocol": protocol,
                           "load_before": load()}
                    cpu = child_cpu_seconds()
                    record = run_packing(p, work, work / "log.lammps")
                    row["compress_steps"] = record["pack"]["compress_steps"]
                    row["compress_loop_s"] = record["pack"]["compress_loop_seconds"]
                    row["packing"] = stage_row(record["pack"], 5000)
                    row["packing"]["process_cpu_s"] = child_cpu_seconds() - cpu
                    for inflation in (10.0, 30.0):
                        out = work / f"infl{inflation:g}"
                        cpu = child_cpu_seconds()
                        result = run_inflation(record, inflation, work, out, out / "log.lammps")
                        row[f"inflation_{inflation:g}"] = stage_row(result["inflation"], 5000)
                        row[f"inflation_{inflation:g}"]["process_cpu_s"] = child_cpu_seconds() - cpu
                        row[f"inflation_{inflation:g}"]["contacts_changed"] = result["inflation"]["contacts_changed"]
                    row["load_after"] = load()
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    merge(key, rows)


def part_big(args) -> None:
    from kappamap.simulate import FireSettings

    n = 42876
    with tempfile.TemporaryDirectory() as tmp:
        p = PackParams(n_atoms=n, k_n=2000.0, phi=0.647, drag_ratio=0.0035, seed=args.seeds[0],
                       protocol=args.protocol, fire=FireSettings(max_iterations=args.max_iterations),
                       max_steps=args.max_iterations)
        work = Path(args.workdir) if args.workdir else Path(tmp) / "big"
        t0 = time.perf_counter()
        row = {"n_atoms": n, "k_n": 2000.0, "phi": 0.647, "seed": p.seed, "protocol": p.protocol,
               "ranks": 2, "load_before": load()}
        try:
            record = run_packing(p, work, work / "log.lammps", launcher=Launcher(ranks=2, mpi="mpirun"))
            row["packing"] = stage_row(record["pack"], n)
            row["compress_steps"] = record["pack"]["compress_steps"]
            row["compress_loop_s"] = record["pack"]["compress_loop_seconds"]
            row["placement_s"] = record["pack"]["placement_seconds"]
        finally:
            row["wall_s"] = time.perf_counter() - t0
            row["load_after"] = load()
            log = work / "log.lammps"
            if log.exists():
                keep = OUT.parent / f"protocols_big_{p.protocol}.log"
                keep.write_text(log.read_text())
                row["log"] = keep.name
        print(json.dumps(row), flush=True)
        merge(f"big_{p.protocol}", row)


def part_dependence(args) -> None:
    from kappamap.analysis import analyse_run

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            p = PackParams(n_atoms=args.n, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=seed, protocol="fire")
            work = Path(tmp) / f"pack{seed}"
            record = run_packing(p, work, work / "log.lammps")
            for inflation in (10.0, 30.0):
                for protocol in PROTOCOLS:
                    rec = {**record, "parameters": {**record["parameters"], "protocol": protocol}}
                    out = work / f"infl{inflation:g}_{protocol}"
                    run = run_inflation(rec, inflation, work, out, out / "log.lammps")
                    result = analyse_run(run, work / "state.dump", out / "state.dump", out / "profile.nc",
                                         out / "profile.png")
                    fit = result["fit"]
                    row = {"seed": seed, "inflation": inflation, "protocol": protocol, "n_atoms": args.n,
                           "steps": run["inflation"]["steps"], "loop_s": run["inflation"]["loop_seconds"],
                           "converged": run["converged"], "kappa": fit["kappa"], "kappa_err": fit["kappa_err"],
                           "kappa2": fit["kappa2"], "delta_bic": fit["delta_bic"], "response": fit["response"],
                           "contacts_changed": run["inflation"]["contacts_changed"],
                           "d2min_mean": result["plasticity"]["d2min_mean"],
                           "nonaffine_fraction_median": result["plasticity"]["nonaffine_fraction_median"],
                           "pressure_over_k_n_after": run["inflation"]["pressure_over_k_n"]}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    merge("dependence", rows)


def part_phij(args) -> None:
    from scipy.optimize import curve_fit

    from kappamap.simulate import FireSettings

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for phi in args.phis or [0.60, 0.61, 0.615, 0.62, 0.625, 0.63, 0.64, 0.66, 0.70]:
            for seed in args.seeds:
                p = PackParams(n_atoms=args.n, k_n=2000.0, phi=phi, drag_ratio=0.0035, seed=seed, protocol="fire",
                               fire=FireSettings(max_iterations=args.max_iterations))
                work = Path(tmp) / f"{phi}_{seed}"
                record = run_packing(p, work, work / "log.lammps")
                pack = record["pack"]
                rows.append({"n_atoms": args.n, "phi": phi, "seed": seed, "converged": pack["converged"],
                             "pressure_over_k_n": pack["pressure_over_k_n"], "contact_number": pack["contact_number"],
                             "rattler_fraction": pack["rattler_fraction"], "steps": pack["steps"]})
                print(json.dumps(rows[-1]), flush=True)
    phi = np.array([r["phi"] for r in rows])
    pressure = np.array([r["pressure_over_k_n"] for r in rows])
    # converged, jammed packings only (an unjammed state relaxes to P = 0 within round-off)
    ok = (pressure > 1e-7) & np.array([r["converged"] for r in rows])

    def law(x, log_a, phi_j, alpha):
        return log_a + alpha * np.log(np.clip(x - phi_j, 1e-9, None))

    popt, pcov = curve_fit(law, phi[ok], np.log(pressure[ok]), p0=(0.0, phi[ok].min() - 0.01, 1.5),
                           bounds=([-20, 0.55, 0.5], [20, phi[ok].min() - 1e-4, 4.0]))
    err = np.sqrt(np.diag(pcov))
    fit = {"A": float(np.exp(popt[0])), "phi_J": float(popt[1]), "phi_J_err": float(err[1]),
           "alpha": float(popt[2]), "alpha_err": float(err[2]),
           "note": "least squares in log(P/k_n); errors from the covariance of the seed-scattered points"}
    print(json.dumps(fit))
    merge(f"phij_n{args.n}", {"rows": rows, "fit": fit})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=["placement", "driver", "n5000", "big", "dependence", "phij"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--n", type=int, default=3000)
    parser.add_argument("--protocol", default="fire")
    parser.add_argument("--max-iterations", type=int, default=2_000_000,
                        help="big: iteration (FIRE) or step (MD) limit of the relaxation")
    parser.add_argument("--workdir", default=None, help="big: keep the run's files here")
    parser.add_argument("--phis", type=float, nargs="+", default=None,
                        help="n5000: default 0.65 0.647; phij: default 0.60 ... 0.70")
    args = parser.parse_args()
    globals()[f"part_{args.part}"](args)


if __name__ == "__main__":
    main()
