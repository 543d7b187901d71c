"""Calibrate the decision rule on surrogate nulls built from real noise.

Every real run of the seed-scatter sweep gives surrogates (see
:mod:`kappamap.surrogates`): its cleaned, sign-flipped residual plus a known
truth -- classical with the run's own classical amplitude, or screened with
kappa = 0.3, 0.5, 0.8 per lj length and the same d0 at the inflated radius (a
realistic amplitude).  Each surrogate is profiled with the error model (its own
covariance, estimated from the surrogate as from a real run) and fitted with
the GLS fit.  Measured:

* the surrogates' shell-mean variance against the seed-to-seed variance of the
  same points (with and without the shell-mean scaling of step 4);
* the false-"anomalous" rate on classical truth, and the rate of the other
  classes;
* the coverage of the kappa interval [kappa_lo, kappa_hi] for screened truth;
* the detection power (fraction "anomalous") against kappa, and its
  dependence on the delta_bic threshold, from which a threshold is proposed.

Runs are found anywhere under RUNS_DIR (a ``run.json`` record beside its final
dump) and grouped by their records' coordinates, never by path names; every
system size N gets its own results file.  Run (writes
validation/results/calibration_n<N>.json):

    .venv/bin/python validation/calibrate.py --runs RUNS_DIR [--per-run 3] [--radial-block 3|none]

With ``--radii floating`` the surrogates are fitted in the floating-radii mode
(the nulls are the same: classical truth vanishing at the wall);
``validation/results/calibration_floating.json`` was made with it.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from kappamap.dump import read_dump
from kappamap.fit import fit_dataset
from kappamap.models import classical_basis
from kappamap.profile import DEFAULT_WALL_EXCLUSION, profile_from_radial, radial_displacement
from kappamap.shellnoise import DEFAULT_CORRECTION, ERROR_MODEL, SPECTRAL_CORRECTION
from kappamap.surrogates import DEFAULT_RADIAL_BLOCK, classical_truth, clean_residual, screened_truth, surrogate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import find_runs, git_commit, point_label, point_of, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
KAPPAS = (0.3, 0.5, 0.8)
THRESHOLDS = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0)
TARGET_FALSE_ANOMALOUS = 0.02


def load_run(run_dir: Path) -> tuple[dict, object]:
    record = json.loads((run_dir / "run.json").read_text())
    rd = radial_displacement(read_dump(run_dir.parent / "pack" / "state.dump"), read_dump(run_dir / "state.dump"))
    return record, rd


def shell_means(rd, edges: np.ndarray, keep: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(edges, rd.r[keep], side="right") - 1
    n = len(edges) - 1
    ok = (idx >= 0) & (idx < n)
    cnt = np.bincount(idx[ok], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.bincount(idx[ok], weights=rd.d_r[keep][ok], minlength=n) / cnt


def binomial(k: int, n: int) -> dict:
    p = k / n if n else math.nan
    return {"rate": p, "count": k, "n": n,
            "err": math.sqrt(p * (1 - p) / n) if n else math.nan}


def rate_by_run(fits: list[dict], hit) -> dict:
    """Binomial rate of ``hit`` over ``fits``, and its error with the run as the unit.

    The surrogates of one run share its residual, so they are not independent: the
    between-run error (standard deviation of the per-run rates over sqrt(runs)) is the
    honest one when hits cluster in a few runs.
    """
    out = binomial(sum(bool(hit(f)) for f in fits), len(fits))
    per_run = collections.defaultdict(list)
    for f in fits:
        per_run[f["run"]].append(bool(hit(f)))
    rates = np.array([np.mean(v) for v in per_run.values()])
    out["runs"] = len(rates)
    out["runs_with_hits"] = int(np.sum(rates > 0))
    out["err_between_runs"] = float(np.std(rates, ddof=1) / math.sqrt(len(rates))) if len(rates) > 1 else math.nan
    return out




def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="the sweep's results/runs directory")
    ap.add_argument("--out", default=str(HERE / "results" / "calibration_n{n_atoms}.json"),
                    help="output path; {n_atoms} is replaced by N (one file per N)")
    ap.add_argument("--radial-block", default=str(DEFAULT_RADIAL_BLOCK),
                    help="shells per block of independent sign flips (none: one sign per sector for all shells)")
    ap.add_argument("--per-run", type=int, default=3, help="fitted surrogates per run and truth")
    ap.add_argument("--check-per-run", type=int, default=12,
                    help="surrogates per run for the shell-mean variance check (no fit)")
    ap.add_argument("--max-runs", type=int, default=None, help="use at most this many runs")
    ap.add_argument("--n-atoms", type=int, nargs="*", default=None, help="only runs of these system sizes")
    ap.add_argument("--seed", type=int, default=20261215)
    ap.add_argument("--l-remove", type=int, default=2,
                    help="highest spherical-harmonic degree removed from the residual per shell before the flips")
    ap.add_argument("--radii", choices=("physical", "floating"), default="physical",
                    help="fit mode of the radii (kappamap.fit.floating)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    block = None if args.radial_block.strip().lower() == "none" else int(args.radial_block)
    run_dirs = find_runs(args.runs)
    if args.max_runs:
        run_dirs = run_dirs[:: max(1, len(run_dirs) // args.max_runs)][: args.max_runs]
    wx = DEFAULT_WALL_EXCLUSION
    fits_by_n: dict = collections.defaultdict(list)
    check_by_n: dict = collections.defaultdict(lambda: collections.defaultdict(
        lambda: {"seed_means": [], "sur_var": [], "sur_var_plain": [], "model_var": []}))
    for n_run, run_dir in enumerate(run_dirs):
        if args.n_atoms and int(json.loads((run_dir / "run.json").read_text())["parameters"]["n_atoms"]) not in args.n_atoms:
            continue
        record, rd = load_run(run_dir)
        r_out = float(record["derived"]["r_out"])
        point = point_of(record)
        n_atoms = int(record["parameters"]["n_atoms"])
        fits, check = fits_by_n[n_atoms], check_by_n[n_atoms]
        edges = np.arange(math.ceil(r_out) + 1, dtype=float)
        keep = rd.r <= r_out - wx
        residual, amp = clean_residual(rd, r_out, edges, l_remove=args.l_remove, r_min=rd.r_in)
        check[point]["seed_means"].append(shell_means(rd, edges, keep))
        # the error model's variance of this run: both scatters are measured in its units
        real = profile_from_radial(rd, r_out, slab_half_width=None, wall_exclusion=wx)
        check[point]["model_var"].append(np.diag(real["d_r_cov"].to_numpy()))
        # shell-mean variance of the surrogates of this run (classical truth, no fit)
        truth0 = classical_truth(amp, r_out)
        for key, factor in (("sur_var", SPECTRAL_CORRECTION), ("sur_var_plain", None)):
            m = np.array([shell_means(surrogate(rd, residual, truth0, edges, r_out, rng,
                                                shell_mean_factor=factor, radial_block=block), edges, keep)
                          for _ in range(args.check_per_run)])
            check[point][key].append(np.var(m, axis=0, ddof=1))
        d0 = amp * float(classical_basis(rd.r_in, r_out))
        truths = [("classical", 0.0, truth0)] + [
            (f"kappa={k:g}", k, screened_truth(k, d0, rd.r_in, r_out)) for k in KAPPAS]
        for name, kappa, truth in truths:
            for _ in range(args.per_run):
                sur = surrogate(rd, residual, truth, edges, r_out, rng, radial_block=block)
                ds = profile_from_radial(sur, r_out, slab_half_width=None, wall_exclusion=wx)
                fr = fit_dataset(ds, radii=args.radii)
                fits.append({"point": point_label(point), "run": str(run_dir.relative_to(args.runs)), "truth": name,
                             "kappa_true": kappa, "response": fr.response, "delta_bic": fr.delta_bic,
                             "kappa": fr.kappa, "kappa2": fr.kappa2, "kappa_lo": fr.kappa_lo,
                             "kappa_hi": fr.kappa_hi, "kappa_at_bound": bool(fr.kappa_at_bound),
                             "snr": fr.snr, "chi2_red_classical": fr.chi2_red_classical,
                             "p_classical": fr.p_classical})
        if n_run % 10 == 0:
            print(f"{n_run + 1}/{len(run_dirs)} runs, {time.time() - t0:.0f} s", flush=True)
    for n_atoms in sorted(fits_by_n):
        summarise(args, n_atoms, fits_by_n[n_atoms], check_by_n[n_atoms], block, wx, t0)
    return 0


def summarise(args, n_atoms: int, fits: list[dict], check: dict, block, wx: float, t0: float) -> None:
    """Rates, threshold scan and the surrogate check of one system size; writes its results file."""
    # 1. surrogate shell-mean variance vs seed variance, both over the error model's variance:
    #    seed: sum_p S_pk / v_pk / sum_p (n_p - 1); surrogate: mean over runs of var_sur / v
    n_sh = min(len(v) for c in check.values() for v in c["seed_means"])
    seed_num = np.zeros(n_sh)
    seed_dof = np.zeros(n_sh)
    sur = {"sur_var": [], "sur_var_plain": []}
    for c in check.values():
        sm = np.array([v[:n_sh] for v in c["seed_means"]])
        mv = np.array([v[:n_sh] for v in c["model_var"]])
        if len(sm) < 2:
            continue
        vbar = np.nanmean(mv, axis=0)
        ok = np.isfinite(vbar) & np.all(np.isfinite(sm), axis=0)
        seed_num[ok] += (np.sum((sm - sm.mean(0)) ** 2, axis=0) / vbar)[ok]
        seed_dof[ok] += len(sm) - 1
        for key in sur:
            sur[key].append(np.where(ok, np.array([v[:n_sh] for v in c[key]]).mean(0) / vbar, np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        seed_rel = np.where(seed_dof > 0, seed_num / seed_dof, np.nan)
        surrogate_check = {
            "seed_variance_over_model": seed_rel.tolist(),
            "surrogate_variance_over_model": np.nanmean(sur["sur_var"], axis=0).tolist(),
            "surrogate_plain_flips_variance_over_model": np.nanmean(sur["sur_var_plain"], axis=0).tolist(),
            "seed_dof": seed_dof.tolist(),
        }
        surrogate_check["surrogate_over_seed"] = (np.array(surrogate_check["surrogate_variance_over_model"])
                                                  / seed_rel).tolist()
        surrogate_check["surrogate_plain_flips_over_seed"] = (
            np.array(surrogate_check["surrogate_plain_flips_variance_over_model"]) / seed_rel).tolist()

    # 2. rates
    by_truth = collections.defaultdict(list)
    for f in fits:
        by_truth[f["truth"]].append(f)
    rates: dict = {}
    for name, fs in by_truth.items():
        resp = collections.Counter(f["response"] for f in fs)
        entry = {"n": len(fs), "responses": dict(resp),
                 "anomalous": rate_by_run(fs, lambda f: f["response"] == "anomalous")}
        if name != "classical":
            k = fs[0]["kappa_true"]
            cov = [f["kappa_lo"] <= k <= f["kappa_hi"] for f in fs
                   if math.isfinite(f["kappa_lo"]) and math.isfinite(f["kappa_hi"])]
            entry["coverage"] = binomial(int(np.sum(cov)), len(cov))
            entry["median_kappa"] = float(np.nanmedian([f["kappa"] for f in fs]))
        rates[name] = entry

    # 3. threshold scan on delta_bic (anomalous = screened, kappa2 > 0, not at the bound, snr >= 3)
    def called(f: dict, t: float) -> bool:
        return (f["delta_bic"] > t and f["kappa2"] > 0 and not f["kappa_at_bound"] and f["snr"] >= 3)

    scan = []
    for t in THRESHOLDS:
        row = {"delta_bic_threshold": t,
               "false_anomalous": rate_by_run(by_truth["classical"], lambda f: called(f, t))}
        for k in KAPPAS:
            row[f"power_kappa={k:g}"] = rate_by_run(by_truth[f"kappa={k:g}"], lambda f: called(f, t))
        scan.append(row)
    proposed = next((r["delta_bic_threshold"] for r in scan
                     if r["false_anomalous"]["rate"] <= TARGET_FALSE_ANOMALOUS), None)

    out = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "commit": git_commit(),
        "error_model": ERROR_MODEL,
        "variance_correction": DEFAULT_CORRECTION,
        "surrogate_shell_mean_scaling": "none (plain sign flips); the scaled variant is only checked",
        "surrogate_radial_block": "none (one sign per sector for all shells)" if block is None else block,
        "wall_exclusion": wx,
        "n_atoms": n_atoms,
        "radii": args.radii,
        "runs": sum(len(c["seed_means"]) for c in check.values()),
        "points": sorted(point_label(p) for p in check),
        "seeds_per_point": sorted({len(c["seed_means"]) for c in check.values()}),
        "surrogates_per_run_and_truth": args.per_run,
        "sectors": "12 icosahedral cones, randomly rotated per surrogate",
        "l_remove": args.l_remove,
        "surrogate_vs_seed_variance": surrogate_check,
        "rates": rates,
        "threshold_scan": scan,
        "target_false_anomalous": TARGET_FALSE_ANOMALOUS,
        "proposed_delta_bic_threshold": proposed,
        "seconds": time.time() - t0,
    }


    write_results(Path(args.out.format(n_atoms=n_atoms)), out)
    print("surrogate / seed shell-mean variance (scaled):", np.round(surrogate_check["surrogate_over_seed"], 2))
    print("surrogate / seed shell-mean variance (plain flips):",
          np.round(surrogate_check["surrogate_plain_flips_over_seed"], 2))
    for name, e in rates.items():
        print(name, e["responses"], "anomalous %.3f +- %.3f (binomial), +- %.3f (between runs; %d of %d runs)" % (
                  e["anomalous"]["rate"], e["anomalous"]["err"], e["anomalous"]["err_between_runs"],
                  e["anomalous"]["runs_with_hits"], e["anomalous"]["runs"]),
              ("coverage %.3f +- %.3f" % (e["coverage"]["rate"], e["coverage"]["err"])) if "coverage" in e else "")
    for r in scan:
        print(f"delta_bic > {r['delta_bic_threshold']:>4g}: false anomalous {r['false_anomalous']['rate']:.3f}  "
              + "  ".join(f"power {k:g}: {r[f'power_kappa={k:g}']['rate']:.2f}" for k in KAPPAS))
    print(f"N={n_atoms}: proposed delta_bic threshold:", proposed, f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    raise SystemExit(main())
