"""Calibrate the joint fit of a point's seeds on surrogate nulls built from real noise.

The phase-map summary classifies every parameter point by one joint fit of all its
seeds (one kappa2, each seed its own covariance and amplitude; see docs/fit.md).
This script measures that rule the way ``calibrate.py`` measures the single-run
rule: for every point of the seed-scatter sweep, each of its seeds gives one
surrogate (its cleaned, sign-flipped real residual, :mod:`kappamap.surrogates`)
around a common truth -- classical with each seed's own classical amplitude, or
screened with kappa = 0.3, 0.5, 0.8 per lj length and each seed's own d0 -- and the
surrogates of all seeds are fitted jointly.  Measured: the false-"anomalous" rate
of the joint fit on classical truth, its kappa-interval coverage and its power.

Runs are found anywhere under RUNS_DIR and grouped by their records'
coordinates (never by path names); every system size N gets its own results
file.  Run (writes validation/results/calibration_joint_n<N>.json):

    .venv/bin/python validation/calibrate_joint.py --runs RUNS_DIR [--replicas 8] [--l-remove auto] [--radial-block 3|none]

The surrogates' cleaning degree is chosen as in ``calibrate.py`` (``--l-remove auto``:
the degree whose surrogates match the seed scatter at each size) and recorded.
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
import time
from pathlib import Path

import numpy as np

from kappamap.fit import fit_joint, profile_input
from kappamap.fit.classify import DELTA_BIC_ANOMALOUS
from kappamap.models import classical_basis
from kappamap.profile import DEFAULT_WALL_EXCLUSION, profile_from_radial
from kappamap.surrogates import DEFAULT_RADIAL_BLOCK, classical_truth, screened_truth, surrogate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import (KAPPAS, L_REMOVE_HELP, THRESHOLDS, binomial, is_match, parse_l_remove,  # noqa: E402
                       prepare_size, runs_by_size)
from common import command_line, find_runs, git_commit, point_label, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent


def fit_options(args: argparse.Namespace) -> dict:
    """Options of the joint fits from the command line (the fit's defaults unless given)."""
    options = {"shell_scatter_variance": not args.no_shell_scatter}
    if args.seeds_agree_check != "default":
        options["seeds_agree_check"] = args.seeds_agree_check == "1"
    return options


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="the sweep's results/runs directory")
    ap.add_argument("--out", default=str(HERE / "results" / "calibration_joint_n{n_atoms}.json"),
                    help="output path; {n_atoms} is replaced by N (one file per N)")
    ap.add_argument("--radial-block", default=str(DEFAULT_RADIAL_BLOCK),
                    help="shells per block of independent sign flips (none: one sign per sector for all shells)")
    ap.add_argument("--replicas", type=int, default=8, help="joint surrogate ensembles per point and truth")
    ap.add_argument("--seed", type=int, default=20261216)
    ap.add_argument("--n-atoms", type=int, nargs="*", default=None, help="only runs of these system sizes")
    ap.add_argument("--no-shell-scatter", action="store_true",
                    help="joint fits without the seeds' between-seed variance of each shell")
    ap.add_argument("--seeds-agree-check", choices=("0", "1", "default"), default="default",
                    help="joint fits with (1) or without (0) the test that the seeds agree on kappa")
    ap.add_argument("--l-remove", default="auto", help=L_REMOVE_HELP + " (calibrate.prepare_size)")
    ap.add_argument("--check-per-run", type=int, default=8,
                    help="surrogates per run for choosing the cleaning degree among several (no fit)")
    args = ap.parse_args(argv)
    args.command = command_line(__file__, argv)  # recorded in the results file
    candidates = parse_l_remove(args.l_remove)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    block = None if args.radial_block.strip().lower() == "none" else int(args.radial_block)
    for n_atoms, dirs in runs_by_size(find_runs(args.runs), args.n_atoms).items():
        runs, choice = prepare_size(dirs, candidates, args.check_per_run, args.seed, block, DEFAULT_WALL_EXCLUSION,
                                    scaled_check=False, match=is_match(args.l_remove))
        points: dict = collections.defaultdict(list)
        for run in runs:
            points[run["point"]].append((run["rd"], run["residual"], run["amp"], run["r_out"], run["edges"]))
        print(f"N={n_atoms}: median surrogate / seed variance by l_remove "
              f"{ {l: round(v, 2) for l, v in choice['median_surrogate_over_seed'].items()} }: "
              f"l_remove = {choice['l_remove']}", flush=True)
        single = sorted(point_label(k) for k, v in points.items() if len(v) < 2)
        points = {k: v for k, v in points.items() if len(v) >= 2}  # a joint fit needs two seeds
        if single:
            print(f"N={n_atoms}: left out (one seed only): {', '.join(single)}", flush=True)
        if not points:
            continue
        print(f"N={n_atoms}: {sum(map(len, points.values()))} runs in {len(points)} points loaded, "
              f"{time.time() - t0:.0f} s", flush=True)
        calibrate_size(args, n_atoms, points, block, rng, t0, choice)
    return 0


def calibrate_size(args, n_atoms: int, points: dict, block, rng: np.random.Generator, t0: float,
                   choice: dict) -> None:
    """Joint-fit calibration of one system size; writes its results file."""
    fits = []
    for n_point, (key, seeds) in enumerate(sorted(points.items())):
        r_out = float(np.mean([s[3] for s in seeds]))
        r_in = float(np.mean([s[0].r_in for s in seeds]))
        for truth_name, kappa in [("classical", 0.0)] + [(f"kappa={k:g}", k) for k in KAPPAS]:
            for _ in range(args.replicas):
                inputs = []
                for rd, residual, amp, ro, edges in seeds:
                    d0 = amp * float(classical_basis(rd.r_in, ro))
                    truth = classical_truth(amp, ro) if kappa == 0 else screened_truth(kappa, d0, rd.r_in, ro)
                    sur = surrogate(rd, residual, truth, edges, ro, rng, radial_block=block)
                    ds = profile_from_radial(sur, ro, slab_half_width=None, wall_exclusion=DEFAULT_WALL_EXCLUSION)
                    inputs.append(profile_input(ds)[0])
                fr = fit_joint(inputs, r_out, r_in, **fit_options(args))
                fits.append({"point": point_label(key), "truth": truth_name, "kappa_true": kappa, "response": fr.response,
                             "delta_bic": fr.delta_bic, "kappa": fr.kappa, "kappa2": fr.kappa2,
                             "kappa_lo": fr.kappa_lo, "kappa_hi": fr.kappa_hi,
                             "kappa_at_bound": bool(fr.kappa_at_bound), "snr": fr.snr,
                             "kappa_heterogeneity_q": fr.kappa_heterogeneity_q,
                             "kappa_heterogeneity_p": fr.kappa_heterogeneity_p,
                             "n_seeds": len(inputs)})
        print(f"{n_point + 1}/{len(points)} points, {time.time() - t0:.0f} s", flush=True)

    by_truth = collections.defaultdict(list)
    for f in fits:
        by_truth[f["truth"]].append(f)
    rates = {}
    for name, fs in by_truth.items():
        resp = collections.Counter(f["response"] for f in fs)
        entry = {"n": len(fs), "responses": dict(resp), "anomalous": binomial(resp.get("anomalous", 0), len(fs))}
        if name != "classical":
            k = fs[0]["kappa_true"]
            ok = [f for f in fs if math.isfinite(f["kappa_lo"]) and math.isfinite(f["kappa_hi"])]
            entry["coverage"] = binomial(sum(f["kappa_lo"] <= k <= f["kappa_hi"] for f in ok), len(ok))
            entry["median_kappa"] = float(np.nanmedian([f["kappa"] for f in fs]))
        rates[name] = entry

    def called(f: dict, t: float) -> bool:
        return f["delta_bic"] > t and f["kappa2"] > 0 and not f["kappa_at_bound"] and f["snr"] >= 3

    scan = [{"delta_bic_threshold": t,
             "false_anomalous": binomial(sum(called(f, t) for f in by_truth["classical"]), len(by_truth["classical"])),
             **{f"power_kappa={k:g}": binomial(sum(called(f, t) for f in by_truth[f"kappa={k:g}"]),
                                               len(by_truth[f"kappa={k:g}"])) for k in KAPPAS}}
            for t in THRESHOLDS]
    out = {"command": args.command, "commit": git_commit(),
           "rule_delta_bic_anomalous": DELTA_BIC_ANOMALOUS, "n_atoms": n_atoms, "points": len(points),
           "surrogate_radial_block": "none (one sign per sector for all shells)" if block is None else block,
           "l_remove": choice["l_remove"], "l_remove_choice": choice,
           "seeds_per_point": sorted({len(s) for s in points.values()}), "replicas": args.replicas,
           "fit_options": fit_options(args),
           "rates": rates, "threshold_scan": scan, "fits": fits, "seconds": time.time() - t0}
    write_results(Path(args.out.format(n_atoms=n_atoms)), out)
    for name, e in rates.items():
        print(name, e["responses"], "anomalous %.3f +- %.3f" % (e["anomalous"]["rate"], e["anomalous"]["err"]),
              ("coverage %.3f +- %.3f" % (e["coverage"]["rate"], e["coverage"]["err"])) if "coverage" in e else "")
    for r in scan:
        print(f"delta_bic > {r['delta_bic_threshold']:>4g}: false anomalous {r['false_anomalous']['rate']:.3f}  "
              + "  ".join(f"power {k:g}: {r[f'power_kappa={k:g}']['rate']:.2f}" for k in KAPPAS))



if __name__ == "__main__":
    raise SystemExit(main())
