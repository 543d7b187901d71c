"""Validate the error model of the shell means against the scatter between seeds.

For every run of a seed-scatter sweep (``validation/seed_scatter.yaml``: 6
packing points x 2 inflations x 8 seeds at N = 4000) the profile is rebuilt
from the dumps, and the shell variances are estimated from that one run:
the independent-particle variance, the uncorrected low-l spectrum variance
(:mod:`kappamap.shellnoise`), and the spectrum variance times the variance
factor ``g(r_mean / r_out)``.

The factor is fitted by maximum likelihood (scaled chi-square) on the seed
scatter.  It is validated by two-fold cross-validation over the packing points
(k_n, phi): the factor fitted on the points of one fold is judged on the
points of the other, so every validation number comes from points the factor
never saw.  The two inflations of one packing share its disorder, so they are
always in the same fold, and the table is given per inflation as well as
pooled.

Per shell k and point p with n_p seeds: the seed scatter
``S_pk = sum_s (m_psk - mean_s m_psk)**2`` has ``n_p - 1`` degrees of freedom,
and the pooled ratio is ``sum_p S_pk / v_pk / sum_p (n_p - 1)``, with ``v_pk``
the mean stated variance of the point's seeds.  It is 1 for a correct error
model; its own sampling error is about ``sqrt(2 / dof)``.

Run (writes validation/results/seed_scatter.json and .png, prints the table):

    .venv/bin/python validation/seed_scatter.py --runs RUNS_DIR

``RUNS_DIR`` is the sweep's ``results/runs`` directory.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import optimize

from kappamap.dump import read_dump
from kappamap.models import classical_basis
from kappamap.profile import radial_displacement, shell_average
from kappamap.shellnoise import ERROR_MODEL, shell_covariance, variance_factor

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: Fold of each packing point (k_n, phi) in the two-fold cross-validation.
FOLDS = {(2000.0, 0.65): 0, (20000.0, 0.70): 0, (200000.0, 0.65): 0,
         (2000.0, 0.70): 1, (20000.0, 0.65): 1, (200000.0, 0.70): 1}
#: Degree of the polynomial of log g(x).
CORRECTION_DEGREE = 2
#: Shells with fewer particles are not fitted (the fit's default min_count).
MIN_COUNT = 10


def run_features(run_dir: Path, wall_exclusion: float, shell_width: float = 1.0) -> dict:
    """Shell means and one-run variance estimates of one run directory (inflation~X)."""
    record = json.loads((run_dir / "run.json").read_text())
    r_out = float(record["derived"]["r_out"])
    rd = radial_displacement(read_dump(run_dir.parent / "pack" / "state.dump"),
                             read_dump(run_dir / "state.dump"))
    keep = rd.r <= r_out - wall_exclusion
    sa = shell_average(rd.r[keep], rd.d_r[keep], shell_width, r_out)
    sc = shell_covariance(rd.rel_before, rd.d_r, sa.edges, keep=keep, r_out=r_out,
                          base="spectral", correction=None)
    sd = np.sqrt(np.diag(sc.cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = sc.cov / np.outer(sd, sd)
    p = record["parameters"]
    return dict(k_n=float(p["k_n"]), phi=round(float(p["phi"]), 4), seed=int(p["seed"]),
                inflation=float(record["inflation"]["inflation_percent"]), r_out=r_out,
                r_in=float(rd.r_in), d_r=sa.d_r, r_mean=sa.r_mean, r_std=sa.r_std, count=sa.count,
                var_ind=sc.var_independent, var_spec=np.diag(sc.cov).copy(), corr=corr,
                method=sc.method, shrinkage=sc.shrinkage)


def point_sums(runs: list[dict], n_shells: int, base: str, correction) -> dict:
    """Per shell: seed scatter, dof and mean stated variance of one point's seeds."""
    d = np.array([r["d_r"][:n_shells] for r in runs])
    rm = np.array([r["r_mean"][:n_shells] for r in runs])
    r_out = float(np.mean([r["r_out"] for r in runs]))
    # shift each seed's shell mean to the point's mean abscissa with the point's
    # classical profile, so the scatter is that of the residual the fit sees
    m = np.nanmean(d, 0)
    rbar = np.nanmean(rm, 0)
    okb = np.isfinite(m) & np.isfinite(rbar)
    b_bar = np.where(okb, classical_basis(np.where(okb, rbar, 1.0), r_out), np.nan)
    amp = float(np.nansum(m[okb] * b_bar[okb]) / np.nansum(b_bar[okb] ** 2))
    b_seed = classical_basis(np.where(np.isfinite(rm), rm, 1.0), r_out)
    d_corr = d - amp * (b_seed - b_bar)
    var = np.array([r["var_ind"][:n_shells] if base == "independent" else r["var_spec"][:n_shells]
                    for r in runs])
    if correction is not None:
        var = var * variance_factor(rm / np.array([[r["r_out"]] for r in runs]), correction)
    cnt = np.array([r["count"][:n_shells] for r in runs])
    fitted = np.all(cnt >= MIN_COUNT, 0) & np.all(np.isfinite(var), 0) & (rbar > np.mean([r["r_in"] for r in runs]))
    dev = d_corr - d_corr.mean(0)
    dev_raw = d - d.mean(0)
    return dict(S=np.where(fitted, (dev**2).sum(0), np.nan),
                S_raw=np.where(fitted, (dev_raw**2).sum(0), np.nan),
                dof=np.where(fitted, len(runs) - 1, 0), v=np.where(fitted, var.mean(0), np.nan),
                x=rbar / r_out, dev=np.where(fitted, dev, np.nan), var_each=var)


def neg_log_likelihood(groups: dict, keys: list, n_shells: int, base: str, correction) -> float:
    """Scaled-chi-square negative log-likelihood per degree of freedom of the seed scatter."""
    total, dof = 0.0, 0.0
    for key in keys:
        ps = point_sums(groups[key], n_shells, base, correction)
        f = ps["dof"] > 0
        total += float(np.sum(ps["dof"][f] * np.log(ps["v"][f]) + ps["S"][f] / ps["v"][f]))
        dof += float(np.sum(ps["dof"][f]))
    return total / dof


def fit_correction(groups: dict, keys: list, n_shells: int, base: str,
                   degree: int | None = None) -> tuple[float, ...]:
    """Maximum-likelihood coefficients of log g(x) on the points ``keys``."""
    degree = CORRECTION_DEGREE if degree is None else degree
    rows = []
    for key in keys:
        ps = point_sums(groups[key], n_shells, base, None)
        for k in range(n_shells):
            if ps["dof"][k] > 0:
                rows.append((ps["x"][k], ps["S"][k], ps["dof"][k], ps["v"][k]))
    x, S, dof, v = (np.array(c, dtype=float) for c in zip(*rows))

    def nll(c: np.ndarray) -> float:
        lg = np.polyval(c[::-1], x)
        return float(np.sum(dof * lg + S / (v * np.exp(lg))))

    c0 = np.zeros(degree + 1)
    c0[0] = math.log(np.sum(S / v) / np.sum(dof))
    res = optimize.minimize(nll, c0, method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9,
                                                                   "maxiter": 20000})
    return tuple(float(c) for c in res.x)


def ratio_table(groups: dict, keys: list, n_shells: int, base: str, correction) -> dict:
    """Pooled ratio (seed variance / stated variance) per shell over ``keys``."""
    num = np.zeros(n_shells)
    num_raw = np.zeros(n_shells)
    dof = np.zeros(n_shells)
    for key in keys:
        ps = point_sums(groups[key], n_shells, base, correction)
        f = ps["dof"] > 0
        num[f] += ps["S"][f] / ps["v"][f]
        num_raw[f] += ps["S_raw"][f] / ps["v"][f]
        dof += ps["dof"]
    with np.errstate(invalid="ignore", divide="ignore"):
        return dict(ratio=np.where(dof > 0, num / dof, np.nan),
                    ratio_raw_abscissa=np.where(dof > 0, num_raw / dof, np.nan), dof=dof)


def neighbour_correlation(groups: dict, keys: list, n_shells: int) -> dict:
    """Seed correlation of neighbouring shell deviations vs the estimator's mean correlation."""
    seed_c, est_c = [], []
    for lag in (1, 2):
        sc_, ec_ = [], []
        for k in range(n_shells - lag):
            a, b, e = [], [], []
            for key in keys:
                ps = point_sums(groups[key], n_shells, "spectral", None)
                if ps["dof"][k] > 0 and ps["dof"][k + lag] > 0:
                    a += list(ps["dev"][:, k] / math.sqrt(ps["v"][k]))
                    b += list(ps["dev"][:, k + lag] / math.sqrt(ps["v"][k + lag]))
                    e += [r["corr"][k, k + lag] for r in groups[key]]
            if len(a) > 3:
                sc_.append(float(np.corrcoef(a, b)[0, 1]))
                ec_.append(float(np.nanmean(e)))
            else:
                sc_.append(math.nan)
                ec_.append(math.nan)
        seed_c.append(sc_)
        est_c.append(ec_)
    return {"seed_lag1": seed_c[0], "estimated_lag1": est_c[0],
            "seed_lag2": seed_c[1], "estimated_lag2": est_c[1]}


def collect(runs_dir: Path, wall_exclusion: float) -> dict:
    groups: dict = collections.defaultdict(list)
    for record in sorted(runs_dir.glob("protocol~*/n_atoms~*/k_n~*/phi~*/drag_ratio~*/seed~*/inflation~*/run.json")):
        run_dir = record.parent
        if not (run_dir / "state.dump").exists() or not (run_dir.parent / "pack" / "state.dump").exists():
            continue
        f = run_features(run_dir, wall_exclusion)
        groups[(f["k_n"], f["phi"], f["inflation"])].append(f)
    return groups




def analyse(groups: dict, n_shells: int) -> dict:
    keys = sorted(groups)
    out: dict = {"points": [dict(k_n=k[0], phi=k[1], inflation=k[2], seeds=len(groups[k]))
                            for k in keys]}
    shells = []
    r_edges = np.arange(n_shells + 1, dtype=float)
    infl = sorted({k[2] for k in keys})
    subsets = {"pooled": keys, **{f"inflation_{i:g}": [k for k in keys if k[2] == i] for i in infl}}
    tables: dict = {}
    for base in ("independent", "spectral"):
        tables[base] = {}
        for name, ks in subsets.items():
            t = ratio_table(groups, ks, n_shells, base, None)
            tables[base][name] = {"ratio": t["ratio"].tolist(), "dof": t["dof"].tolist(),
                                  "ratio_raw_abscissa": t["ratio_raw_abscissa"].tolist()}
        # two-fold cross-validation of the correction
        cv: dict = {}
        coefs = {}
        for fold in (0, 1):
            train = [k for k in keys if FOLDS.get((k[0], k[1])) == fold]
            coefs[fold] = fit_correction(groups, train, n_shells, base)
        for name, ks in subsets.items():
            num = np.zeros(n_shells)
            dof = np.zeros(n_shells)
            for fold in (0, 1):
                test = [k for k in ks if FOLDS.get((k[0], k[1])) == 1 - fold]
                t = ratio_table(groups, test, n_shells, base, coefs[fold])
                f = t["dof"] > 0
                num[f] += t["ratio"][f] * t["dof"][f]
                dof += t["dof"]
            with np.errstate(invalid="ignore", divide="ignore"):
                cv[name] = {"ratio": np.where(dof > 0, num / dof, np.nan).tolist(), "dof": dof.tolist()}
        full = fit_correction(groups, keys, n_shells, base)
        tables[base + "_corrected_cv"] = cv
        tables[base + "_correction"] = {"fold0": coefs[0], "fold1": coefs[1], "all": full}
        ins = {name: ratio_table(groups, ks, n_shells, base, full)["ratio"].tolist()
               for name, ks in subsets.items()}
        tables[base + "_corrected_in_sample"] = ins
    # choice of the degree of log g: out-of-fold likelihood (lower is better)
    selection = {}
    for base in ("independent", "spectral"):
        for degree in (0, 1, 2):
            nll = 0.0
            for fold in (0, 1):
                train = [k for k in keys if FOLDS.get((k[0], k[1])) == fold]
                test = [k for k in keys if FOLDS.get((k[0], k[1])) == 1 - fold]
                c = fit_correction(groups, train, n_shells, base, degree)
                nll += neg_log_likelihood(groups, test, n_shells, base, c) / 2
            selection[f"{base}_degree{degree}"] = nll
    out["cv_neg_log_likelihood_per_dof"] = selection
    out["tables"] = tables
    out["neighbour_correlation"] = neighbour_correlation(groups, keys, n_shells)
    for k in range(n_shells):
        shells.append({"shell": k, "r_lo": r_edges[k], "r_hi": r_edges[k + 1]})
    out["shells"] = shells
    return out


def print_table(res: dict, label: str) -> None:
    t = res["tables"]
    print(f"\n== {label}: observed seed variance / stated variance, per shell ==")
    print(f"{'shell':>5} {'r [lj]':>8} {'dof':>4} {'indep':>6} {'spec':>6} "
          f"{'indepCV':>8} {'specCV':>7} {'specCV10':>8} {'specCV30':>8}")
    for k, sh in enumerate(res["shells"]):
        dof = t["independent"]["pooled"]["dof"][k]
        if dof == 0:
            continue
        infl = [n for n in t["spectral_corrected_cv"] if n.startswith("inflation")]
        print(f"{k:>5} {sh['r_lo']:>3.0f}-{sh['r_hi']:<4.0f} {dof:>4.0f} "
              f"{t['independent']['pooled']['ratio'][k]:>6.2f} {t['spectral']['pooled']['ratio'][k]:>6.2f} "
              f"{t['independent_corrected_cv']['pooled']['ratio'][k]:>8.2f} "
              f"{t['spectral_corrected_cv']['pooled']['ratio'][k]:>7.2f} "
              + " ".join(f"{t['spectral_corrected_cv'][n]['ratio'][k]:>8.2f}" for n in infl))
    print("out-of-fold -log L per dof (lower is better; differences, not values, matter):",
          {k: round(v, 4) for k, v in res["cv_neg_log_likelihood_per_dof"].items()})
    print("correction (all points):", {b: t[b + "_correction"]["all"] for b in ("independent", "spectral")})
    nc = res["neighbour_correlation"]
    print("neighbour correlation, seeds:    ", np.round(nc["seed_lag1"], 2))
    print("neighbour correlation, estimated:", np.round(nc["estimated_lag1"], 2))


def figure(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.2), squeeze=False)
    for ax, (label, res) in zip(axes[0], results.items()):
        t = res["tables"]
        k = np.arange(len(res["shells"]))
        dof = np.array(t["independent"]["pooled"]["dof"])
        f = dof > 0
        for name, lab, mk in (("independent", "independent-particle", "s"),
                              ("spectral", "low-l spectrum, uncorrected", "^")):
            ax.plot(k[f] + 0.5, np.array(t[name]["pooled"]["ratio"])[f], mk + "--", label=lab)
        for name, lab, mk in (("independent_corrected_cv", "independent x g (the error model), out of fold", "o"),):
            for sub, ls in (("inflation_10", ":"), ("inflation_30", "-.")):
                if sub in t[name]:
                    ax.plot(k[f] + 0.5, np.array(t[name][sub]["ratio"])[f], mk + ls, ms=3, alpha=0.6,
                            label=f"{lab}, {sub.replace('inflation_', '+')} %")
            ax.plot(k[f] + 0.5, np.array(t[name]["pooled"]["ratio"])[f], mk + "-", lw=2, label=lab + ", pooled")
        ax.axhspan(0.7, 1.3, color="0.9", zorder=0)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("shell mid-radius r [lj length]")
        ax.set_ylabel("seed variance / stated variance [dimensionless]")
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    global CORRECTION_DEGREE
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="the sweep's results/runs directory")
    ap.add_argument("--config", type=Path, default=HERE / "seed_scatter.yaml")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "seed_scatter.json")
    ap.add_argument("--wall-exclusion", type=float, nargs="+", default=[0.0, 1.4],
                    help="wall exclusions to compare [lj length]")
    ap.add_argument("--degree", type=int, default=2,
                    help="degree of the polynomial of log g(x) in the tables")
    ap.add_argument("--figure-only", action="store_true",
                    help="redraw the figure from the JSON written by an earlier run")
    args = ap.parse_args(argv)
    if args.figure_only:
        saved = json.loads(args.out.read_text())["by_wall_exclusion"]
        figure({f"wall exclusion {k} lj length": v for k, v in saved.items()}, args.out.with_suffix(".png"))
        return 0
    CORRECTION_DEGREE = args.degree
    results = {}
    payload: dict = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "config_file": str(args.config.relative_to(REPO)) if args.config.is_relative_to(REPO) else str(args.config),
        "config": args.config.read_text() if args.config.exists() else None,
        "commit": git_commit(),
        "error_model": ERROR_MODEL,
        "correction_form": f"g(x) = exp(sum_i c_i x^i), i <= {args.degree}, x = r_mean / r_out (dimensionless)",
        "folds": {f"k_n={k[0]:g},phi={k[1]:g}": v for k, v in FOLDS.items()},
        "ratio_definition": "sum_p S_pk / v_pk / sum_p (n_p - 1); S = seed scatter of the shell mean "
                            "(shifted to the point's mean abscissa with the classical profile), v = mean "
                            "stated variance of the point's seeds; 1 = correct",
        "by_wall_exclusion": {},
    }
    for wx in args.wall_exclusion:
        groups = collect(args.runs, wx)
        n_shells = min(len(r["d_r"]) for g in groups.values() for r in g)
        res = analyse(groups, n_shells)
        label = f"wall exclusion {wx:g} lj length"
        results[label] = res
        payload["by_wall_exclusion"][f"{wx:g}"] = res
        print_table(res, label)


    write_results(args.out, payload)
    figure(results, args.out.with_suffix(".png"))
    print(f"\nwrote {args.out} and {args.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
