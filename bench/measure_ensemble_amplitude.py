"""Joint ensemble fit: one amplitude per seed, or one shared?  Measured on synthetic and real profiles.

Synthetic part: 4 seeds with correlated shell noise (C_ij = s_i s_j 0.3^|i-j|,
s = 2e-3 / r lj length, 24 unit shells, r_out = 25) around a screened truth
(kappa = 0.5 per lj length) or a classical one (kappa = 0) whose amplitude scatters from seed to seed by a
relative standard deviation ``amp_scatter`` (0, 0.1, 0.3).  For both
amplitude models: coverage of the kappa interval [kappa_lo, kappa_hi], median
kappa bias, median chi2 per degree of freedom, rate of "anomalous" (false
for the classical truth).

Real part: the result records under a directory (``--records``, e.g. a sweep's
``results/runs``), grouped by parameter point; for every point with at least
two seeds the likelihood-ratio test of equal amplitudes, Delta chi2 =
chi2(shared) - chi2(per seed), in units of the per-seed fit's error scale,
against chi2 with n_seeds - 1 degrees of freedom; and the relative seed
scatter of the per-seed amplitudes.

Run:  .venv/bin/python bench/measure_ensemble_amplitude.py [--records DIR] [--draws 200]
(writes bench/results/ensemble_amplitude.json)
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
from scipy.special import chdtrc

from kappamap.fit import ProfileInput, fit_joint
from kappamap.models import d0_from_amplitude, screened_model
from kappamap.phasemap import ENSEMBLE_DIMS, _coordinates, read_records, seed_profiles

R_OUT, R_IN = 25.0, 0.65
EDGES = np.arange(1.0, 25.0 + 1e-9, 1.0)
KAPPA = 0.5


def _shell_moments(kappa2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = np.linspace(0.0, 1.0, 801)
    rr = EDGES[:-1, None] + u[None, :] * np.diff(EDGES)[:, None]
    w = rr**2
    norm = np.trapezoid(w, rr, axis=1)
    amp = 0.04 / d0_from_amplitude(1.0, kappa2, R_IN, R_OUT)
    mean = np.trapezoid(screened_model(rr, amp, kappa2, R_OUT) * w, rr, axis=1) / norm
    r_mean = np.trapezoid(rr * w, rr, axis=1) / norm
    r_std = np.sqrt(np.trapezoid((rr - r_mean[:, None]) ** 2 * w, rr, axis=1) / norm)
    return mean, r_mean, r_std


def synthetic(draws: int, n_seeds: int = 4, seed: int = 1) -> list[dict]:
    rows = []
    for kappa in (0.0, KAPPA):
        rows += _synthetic_case(kappa, draws, n_seeds, seed)
    return rows


def _synthetic_case(kappa: float, draws: int, n_seeds: int, seed: int) -> list[dict]:
    mean, r_mean, r_std = _shell_moments(kappa**2)
    sem = 2e-3 / r_mean
    idx = np.arange(len(sem))
    cov = np.outer(sem, sem) * 0.3 ** np.abs(idx[:, None] - idx[None, :])
    chol = np.linalg.cholesky(cov)
    rows = []
    for scatter in (0.0, 0.1, 0.3):
        rng = np.random.default_rng(seed)
        stats: dict[str, list] = {"per-seed": [], "shared": []}
        for _ in range(draws):
            profiles = [ProfileInput(r=r_mean, d_r=mean * (1 + scatter * rng.standard_normal())
                                     + chol @ rng.standard_normal(len(sem)),
                                     d_r_sem=sem, cov=cov, r_spread=r_std) for _ in range(n_seeds)]
            for model, shared in (("per-seed", False), ("shared", True)):
                f = fit_joint(profiles, R_OUT, R_IN, shared_amplitude=shared)
                stats[model].append((f.kappa_lo <= kappa <= f.kappa_hi, f.kappa - kappa, f.chi2_red_screened,
                                     f.response == "anomalous"))
        for model, values in stats.items():
            v = np.array(values, dtype=float)
            rows.append({"amp_scatter": scatter, "amplitude_model": model, "draws": draws, "n_seeds": n_seeds,
                         "kappa_true": kappa, "coverage": float(v[:, 0].mean()),
                         "median_kappa_bias": float(np.median(v[:, 1])),
                         "median_chi2_red": float(np.median(v[:, 2])), "anomalous_rate": float(v[:, 3].mean())})
    return rows


def real(records_dir: Path) -> dict:
    paths = sorted(records_dir.rglob("result.json"))
    records = read_records(paths)
    groups: dict[tuple, list] = {}
    for r in records:
        c = _coordinates(r)
        groups.setdefault(tuple(c[k] for k in ENSEMBLE_DIMS), []).append(r)
    points = []
    for key, members in sorted(groups.items()):
        if len(members) < 2:
            continue
        inputs, _ = seed_profiles(members)
        r_out, r_in = float(members[0]["profile"]["r_out"]), float(members[0]["profile"]["r_in"])
        per = fit_joint(inputs, r_out, r_in)
        sh = fit_joint(inputs, r_out, r_in, shared_amplitude=True)
        if per.n_seeds_used < 2 or not np.isfinite(per.chi2_screened):
            continue
        scale2 = per.error_scale**2
        dof = per.n_seeds_used - 1
        lr = (sh.chi2_screened - per.chi2_screened) / scale2
        lr_c = (sh.chi2_classical - per.chi2_classical) / scale2
        amps = np.array([a for a in per.amplitudes if np.isfinite(a)])
        points.append({"point": dict(zip(ENSEMBLE_DIMS, key)), "n_seeds": per.n_seeds_used,
                       "covariance": per.covariance, "error_scale": per.error_scale,
                       "delta_chi2_screened": lr, "p_equal_amplitudes_screened": float(chdtrc(dof, lr)),
                       "delta_chi2_classical": lr_c, "p_equal_amplitudes_classical": float(chdtrc(dof, lr_c)),
                       "amplitude_relative_scatter": float(np.std(amps, ddof=1) / abs(np.mean(amps))),
                       "delta_bic_shared_minus_per_seed": float(
                           sh.chi2_screened / scale2 + sh.n_params_screened * np.log(per.n_shells)
                           - per.chi2_screened / scale2 - per.n_params_screened * np.log(per.n_shells)),
                       "kappa_per_seed": per.kappa, "kappa_shared": sh.kappa,
                       "response_per_seed": per.response, "response_shared": sh.response})
    p = np.array([x["p_equal_amplitudes_classical"] for x in points]) if points else np.array([])
    return {"records_dir": str(records_dir), "records": len(records), "points_with_2_or_more_seeds": len(points),
            "fraction_p_below_0.05_classical": float(np.mean(p < 0.05)) if len(p) else None,
            "fraction_p_below_0.05_screened": float(np.mean(
                [x["p_equal_amplitudes_screened"] < 0.05 for x in points])) if points else None,
            "median_amplitude_relative_scatter": float(np.median(
                [x["amplitude_relative_scatter"] for x in points])) if points else None,
            "fraction_bic_prefers_per_seed": float(np.mean(
                [x["delta_bic_shared_minus_per_seed"] > 0 for x in points])) if points else None,
            "points": points}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=Path, default=None, help="directory searched for result.json")
    parser.add_argument("--draws", type=int, default=200,
                        help="synthetic draws per case (0: keep the synthetic part of the output file)")
    parser.add_argument("--output", type=Path,
                        default=Path(__file__).resolve().parent / "results" / "ensemble_amplitude.json")
    args = parser.parse_args()
    out: dict = {"load_average_1_5_15": list(os.getloadavg())}
    previous = json.loads(args.output.read_text()) if args.output.exists() else {}
    out["synthetic"] = synthetic(args.draws) if args.draws > 0 else previous.get("synthetic", [])
    for row in out["synthetic"]:
        print(json.dumps(row))
    if args.records is not None:
        out["real"] = real(args.records)
        print(json.dumps({k: v for k, v in out["real"].items() if k != "points"}))
        for pt in out["real"]["points"]:
            print(json.dumps(pt))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
