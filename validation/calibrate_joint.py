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

Run (writes validation/results/calibration_joint.json):

    .venv/bin/python validation/calibrate_joint.py --runs RUNS_DIR [--replicas 8]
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
from kappamap.surrogates import classical_truth, clean_residual, screened_truth, surrogate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import KAPPAS, THRESHOLDS, binomial, load_run  # noqa: E402
from common import git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="the sweep's results/runs directory")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "calibration_joint.json")
    ap.add_argument("--replicas", type=int, default=8, help="joint surrogate ensembles per point and truth")
    ap.add_argument("--seed", type=int, default=20261216)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    points: dict = collections.defaultdict(list)
    for p in sorted(args.runs.glob("protocol~*/n_atoms~*/k_n~*/phi~*/drag_ratio~*/seed~*/inflation~*/run.json")):
        if (p.parent / "state.dump").exists():
            record, rd = load_run(p.parent)
            q = record["parameters"]
            key = (int(q["n_atoms"]), float(q["k_n"]), round(float(q["phi"]), 4),
                   float(record["inflation"]["inflation_percent"]))
            r_out = float(record["derived"]["r_out"])
            edges = np.arange(math.ceil(r_out) + 1, dtype=float)
            residual, amp = clean_residual(rd, r_out, edges, r_min=rd.r_in)
            points[key].append((rd, residual, amp, r_out, edges))
    print(f"{sum(map(len, points.values()))} runs in {len(points)} points loaded, {time.time() - t0:.0f} s", flush=True)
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
                    sur = surrogate(rd, residual, truth, edges, ro, rng)
                    ds = profile_from_radial(sur, ro, slab_half_width=None, wall_exclusion=DEFAULT_WALL_EXCLUSION)
                    inputs.append(profile_input(ds)[0])
                fr = fit_joint(inputs, r_out, r_in)
                fits.append({"point": key, "truth": truth_name, "kappa_true": kappa, "response": fr.response,
                             "delta_bic": fr.delta_bic, "kappa": fr.kappa, "kappa2": fr.kappa2,
                             "kappa_lo": fr.kappa_lo, "kappa_hi": fr.kappa_hi,
                             "kappa_at_bound": bool(fr.kappa_at_bound), "snr": fr.snr,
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
    out = {"command": " ".join([Path(sys.executable).name, *sys.argv]), "commit": git_commit(),
           "rule_delta_bic_anomalous": DELTA_BIC_ANOMALOUS, "points": len(points),
           "seeds_per_point": sorted({len(s) for s in points.values()}), "replicas": args.replicas,
           "rates": rates, "threshold_scan": scan, "seconds": time.time() - t0}
    write_results(args.out, out)
    for name, e in rates.items():
        print(name, e["responses"], "anomalous %.3f +- %.3f" % (e["anomalous"]["rate"], e["anomalous"]["err"]),
              ("coverage %.3f +- %.3f" % (e["coverage"]["rate"], e["coverage"]["err"])) if "coverage" in e else "")
    for r in scan:
        print(f"delta_bic > {r['delta_bic_threshold']:>4g}: false anomalous {r['false_anomalous']['rate']:.3f}  "
              + "  ".join(f"power {k:g}: {r[f'power_kappa={k:g}']['rate']:.2f}" for k in KAPPAS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
