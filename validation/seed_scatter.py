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

Per system size (``--by-n``; writes validation/results/seed_scatter_by_n.json):

    .venv/bin/python validation/seed_scatter.py --by-n --runs RUNS_DIR [RUNS_DIR ...] \
        --wall-exclusion 1.4 0 --cache FEATURES.pkl

the pooled ratio of the current error model per N, shell, case, inflation,
x = r_mean / r_out band and shell position (with jackknife errors over the
packings), the per-seed leave-one-out pulls (every run judged by its own
stated variance), their link with the runs' plastic activity (D2min), and a
leave-one-N-out comparison of candidate corrections of g.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np
from scipy import optimize

from kappamap.dump import read_dump
from kappamap.models import classical_basis
from kappamap.profile import radial_displacement, shell_average
from kappamap.shellnoise import ERROR_MODEL, shell_covariance, variance_factor

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, find_runs, git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: Fold of each packing point (k_n, phi) in the two-fold cross-validation.
FOLDS = {(2000.0, 0.65): 0, (20000.0, 0.70): 0, (200000.0, 0.65): 0,
         (2000.0, 0.70): 1, (20000.0, 0.65): 1, (200000.0, 0.70): 1}
#: Degree of the polynomial of log g(x).
CORRECTION_DEGREE = 2
#: Shells with fewer particles are not fitted (the fit's default min_count).
MIN_COUNT = 10
#: Largest leverage of a shell in the projected pulls (its pull is divided by 1 - h).
MAX_LEVERAGE = 0.9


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
    result = run_dir / "result.json"
    plastic = json.loads(result.read_text()).get("plasticity", {}) if result.exists() else {}
    return dict(d2min_mean=float(plastic.get("d2min_mean", math.nan)), protocol=str(record.get("protocol", "unknown")), n_atoms=int(p["n_atoms"]), k_n=float(p["k_n"]), phi=round(float(p["phi"]), 4), seed=int(p["seed"]),
                inflation=float(record["inflation"]["inflation_percent"]), r_out=r_out,
                pressure_over_k_n=float(record.get("pack", {}).get("pressure_over_k_n", math.nan)),
                lammps_version=str(record.get("lammps_version", "")),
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


def collect(runs_dir: Path, wall_exclusion: float, cache: Path | None = None) -> dict:
    """Features of every converged run below ``runs_dir``, grouped by point (N, k_n, phi, inflation).

    Runs are found by their records (:func:`common.find_runs`), not by path
    names.  With ``cache`` the features are read from / written to that pickle
    (keyed by the runs directory and the wall exclusion), so a second analysis
    does not rebuild the profiles.
    """
    key = (str(Path(runs_dir).resolve()), float(wall_exclusion))
    store: dict = {}
    if cache is not None and cache.exists():
        store = pickle.loads(cache.read_bytes())
        if key in store:
            return store[key]
    groups: dict = collections.defaultdict(list)
    for run_dir in find_runs(runs_dir):
        record = json.loads((run_dir / "run.json").read_text())
        if "inflation" not in record or not (run_dir.parent / "pack" / "state.dump").exists():
            continue
        if not (record.get("pack", {}).get("converged", True)
                and record["inflation"].get("converged", True)):
            continue
        f = run_features(run_dir, wall_exclusion)
        groups[(f["n_atoms"], f["k_n"], f["phi"], f["inflation"])].append(f)
    groups = dict(groups)
    if cache is not None:
        store[key] = groups
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_bytes(pickle.dumps(store))
    return groups


def analyse(groups: dict, n_shells: int) -> dict:
    keys = sorted(groups)
    out: dict = {"points": [dict(n_atoms=k[0], k_n=k[1], phi=k[2], inflation=k[3], seeds=len(groups[k]))
                            for k in keys]}
    shells = []
    r_edges = np.arange(n_shells + 1, dtype=float)
    infl = sorted({k[3] for k in keys})
    subsets = {"pooled": keys, **{f"inflation_{i:g}": [k for k in keys if k[3] == i] for i in infl}}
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
            train = [k for k in keys if FOLDS.get((k[1], k[2])) == fold]
            coefs[fold] = fit_correction(groups, train, n_shells, base)
        for name, ks in subsets.items():
            num = np.zeros(n_shells)
            dof = np.zeros(n_shells)
            for fold in (0, 1):
                test = [k for k in ks if FOLDS.get((k[1], k[2])) == 1 - fold]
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
                train = [k for k in keys if FOLDS.get((k[1], k[2])) == fold]
                test = [k for k in keys if FOLDS.get((k[1], k[2])) == 1 - fold]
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


#: Terms of log g that the size analysis compares (``--by-n``); each is a
#: function of the shell rows (see :func:`shell_rows`), "x" = r_mean / r_out.
SIZE_TERMS = {
    "x": lambda t: t["x"],
    "log_n": lambda t: np.log(t["n_atoms"] / 4000.0),
    "cut_shell": lambda t: (t["rank_from_cut"] == 0).astype(float),
    "wall_decay": lambda t: np.exp(-t["d_cut"] / 1.4),
    "log_count": lambda t: np.log(t["count"] / 100.0),
    "log_p": lambda t: np.log(t["pressure_over_k_n"] / 1e-3),
    "x2": lambda t: t["x"] ** 2,
    "x_times_log_n": lambda t: t["x"] * np.log(t["n_atoms"] / 4000.0),
    "x2_times_log_n": lambda t: t["x"] ** 2 * np.log(t["n_atoms"] / 4000.0),
    "log_n_times_log_p": lambda t: np.log(t["n_atoms"] / 4000.0) * np.log(t["pressure_over_k_n"] / 1e-3),
}
#: Candidate models of log g: the terms besides the constant.
SIZE_MODELS = {
    "refit_x": ("x",),
    "x_log_n": ("x", "log_n"),
    "x_cut_shell": ("x", "cut_shell"),
    "x_wall_decay": ("x", "wall_decay"),
    "x_log_count": ("x", "log_count"),
    "x_log_p": ("x", "log_p"),
    "x_log_n_cut_shell": ("x", "log_n", "cut_shell"),
    "quadratic_x": ("x", "x2"),
    "linear_x_by_log_n": ("x", "log_n", "x_times_log_n"),
    "quadratic_x_by_log_n": ("x", "x2", "log_n", "x_times_log_n", "x2_times_log_n"),
    "x_log_n_by_log_p": ("x", "log_n", "log_p", "log_n_times_log_p"),
}


#: Bands of x = r_mean / r_out of the per-N tables (dimensionless).
X_BANDS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def case_label(k_n: float, phi: float) -> str:
    return f"k_n={k_n:g},phi={phi:g}"


def shell_rows(groups: dict, wall_exclusion: float, correction=None) -> dict:
    """One row per (point, fitted shell): seed scatter, dof and stated variances.

    ``v_ind`` is the mean independent-particle variance of the point's seeds,
    ``v_model`` the mean variance the model with ``correction`` states
    (default ``DEFAULT_CORRECTION``: the current error model).  Positions:
    ``rank_from_centre`` / ``rank_from_cut`` count the fitted shells from the
    innermost one and from the partial shell next to the wall exclusion (0);
    ``d_cut`` is the distance of the shell's mean radius from the cut
    ``r_out - wall_exclusion`` [lj length].
    """
    from kappamap.shellnoise import DEFAULT_CORRECTION
    correction = DEFAULT_CORRECTION if correction is None else correction
    cols = collections.defaultdict(list)
    for key in sorted(groups):
        runs = groups[key]
        n_sh = min(len(r["d_r"]) for r in runs)
        ps_ind = point_sums(runs, n_sh, "independent", None)
        ps_mod = point_sums(runs, n_sh, "independent", correction)
        r_out = float(np.mean([r["r_out"] for r in runs]))
        fitted = np.nonzero(ps_ind["dof"] > 0)[0]
        count = np.mean([r["count"][:n_sh] for r in runs], 0)
        pk = float(np.nanmean([r.get("pressure_over_k_n", math.nan) for r in runs]))
        for i, k in enumerate(fitted):
            cols["n_atoms"].append(key[0])
            cols["k_n"].append(key[1])
            cols["phi"].append(key[2])
            cols["inflation"].append(key[3])
            cols["seeds"].append(len(runs))
            cols["pressure_over_k_n"].append(pk)
            cols["shell"].append(int(k))
            cols["r_out"].append(r_out)
            cols["x"].append(float(ps_ind["x"][k]))
            cols["r_mean"].append(float(ps_ind["x"][k] * r_out))
            cols["d_cut"].append(float(r_out - wall_exclusion - ps_ind["x"][k] * r_out))
            cols["rank_from_centre"].append(i)
            cols["rank_from_cut"].append(len(fitted) - 1 - i)
            cols["count"].append(float(count[k]))
            cols["S"].append(float(ps_ind["S"][k]))
            cols["dof"].append(float(ps_ind["dof"][k]))
            cols["v_ind"].append(float(ps_ind["v"][k]))
            cols["v_model"].append(float(ps_mod["v"][k]))
    return {k: np.array(v) for k, v in cols.items()}


def pooled_ratio(rows: dict, sel: np.ndarray, v: np.ndarray | None = None) -> dict:
    """Pooled seed variance / stated variance over the rows ``sel``, with dof and sqrt(2/dof)."""
    v = rows["v_model"] if v is None else v
    dof = float(np.sum(rows["dof"][sel]))
    if dof == 0:
        return {"ratio": math.nan, "dof": 0.0, "sampling_error": math.nan, "rows": 0}
    return {"ratio": float(np.sum(rows["S"][sel] / v[sel]) / dof), "dof": dof,
            "sampling_error": math.sqrt(2.0 / dof), "rows": int(np.count_nonzero(sel))}


def _design(rows: dict, terms: tuple) -> np.ndarray:
    return np.column_stack([np.ones(len(rows["S"]))] + [SIZE_TERMS[t](rows) for t in terms])


def fit_log_g(rows: dict, sel: np.ndarray, terms: tuple) -> np.ndarray:
    """Maximum-likelihood coefficients of ``log g = c0 + sum_j c_j term_j`` on the rows ``sel``.

    Each row's seed scatter is a scaled chi-square: ``S ~ g v_ind chi2(dof)``,
    so ``-log L = sum dof log g + S / (g v_ind)`` up to constants (convex in c).
    """
    X = _design(rows, terms)[sel]
    S, dof, v = rows["S"][sel], rows["dof"][sel], rows["v_ind"][sel]

    def nll(c):
        lg = X @ c
        e = S / (v * np.exp(lg))
        return float(np.sum(dof * lg + e)), X.T @ (dof - e)

    c0 = np.zeros(X.shape[1])
    c0[0] = math.log(np.sum(S / v) / np.sum(dof))
    return optimize.minimize(nll, c0, jac=True, method="BFGS").x


def nll_per_dof(rows: dict, sel: np.ndarray, v: np.ndarray) -> float:
    """Scaled-chi-square -log L per dof of the rows ``sel`` under stated variances ``v``."""
    dof, S = rows["dof"][sel], rows["S"][sel]
    return float(np.sum(dof * np.log(v[sel]) + S / v[sel]) / np.sum(dof))


def project_out_classical(dev: np.ndarray, w: np.ndarray, r: np.ndarray, r_out: float):
    """Seed deviations cleared of the classical profile, scaled to unit variance per shell.

    ``dev`` and ``w`` (weights, 1 / variance) have shape (seeds, shells), ``r``
    the shells' radii [lj length].  Each row loses its weighted least-squares
    component along ``r_out**3 / r**2 - r`` and is divided by ``sqrt(1 - h)``,
    ``h`` the shell's leverage, so that ``w * dev**2`` is 1 on average when the
    weights are right.  Returns the deviations and a mask of the shells with
    ``h <= MAX_LEVERAGE`` (the others are not usable).
    """
    b = classical_basis(r, r_out)
    bwb = np.sum(w * b * b, 1, keepdims=True)
    resid = dev - np.sum(w * b * dev, 1, keepdims=True) / bwb * b
    h = w * b * b / bwb
    keep = h <= MAX_LEVERAGE
    return resid / np.sqrt(np.where(keep, 1 - h, 1.0)), keep


def seed_pulls(groups: dict, correction=None, project_classical: bool = False) -> dict:
    """Per seed: how far its shell means lie from the other seeds', in its own stated errors.

    For seed ``s`` of a point with ``n`` seeds and shell ``k``, the pull is
    ``(m_sk - mean_{o != s} m_ok)**2 / (v_sk + sum_{o != s} v_ok / (n - 1)**2)``
    (shell means shifted to the point's mean abscissa as in :func:`point_sums`,
    ``v`` each seed's own stated variance), averaged over the fitted shells.  It
    is 1 on average when every run's stated variance is right, whatever the
    spread of the variances between seeds.  A seed far above 1 is one packing
    whose shells deviate together (a heavy tail), not a mis-scaled shell.
    Returns per point the seeds, their pulls (dimensionless) and the number of
    fitted shells.

    With ``project_classical`` each seed's deviation is first cleared of its
    component along the classical profile ``r_out**3 / r**2 - r`` (weighted
    least squares with the pull's weights), and each shell's squared pull is
    divided by ``1 - h`` with ``h`` its leverage in that projection; shells
    with ``h > MAX_LEVERAGE`` are left out (NaN).  This is the part of the
    seed-to-seed scatter that a fit with a free amplitude cannot absorb: a
    packing whose whole response is stronger or weaker than its neighbours'
    moves only the amplitude, not kappa or the class.
    """
    from kappamap.shellnoise import DEFAULT_CORRECTION
    correction = DEFAULT_CORRECTION if correction is None else correction
    out = {}
    for key in sorted(groups):
        runs = groups[key]
        n_sh = min(len(r["d_r"]) for r in runs)
        ps = point_sums(runs, n_sh, "independent", correction)
        f = ps["dof"] > 0
        n = len(runs)
        m = ps["dev"][:, f]  # deviations from the point mean (a common shift cancels below)
        v = ps["var_each"][:, f]
        others_mean = (m.sum(0) - m) / (n - 1)
        others_var = (v.sum(0) - v) / (n - 1) ** 2
        w = 1.0 / (v + others_var)
        dev = m - others_mean
        if project_classical:
            r_out = float(np.mean([r["r_out"] for r in runs]))
            dev, keep = project_out_classical(dev, w, ps["x"][f] * r_out, r_out)
            z2 = np.where(keep, w * dev**2, np.nan)
        else:
            z2 = w * dev**2
        out[key] = {"seeds": [int(r["seed"]) for r in runs], "pull": np.nanmean(z2, 1).tolist(),
                    "shells": int(np.count_nonzero(f)), "x": ps["x"][f].tolist(),
                    "shell_pull": z2.tolist()}
    return out


def pull_rows(groups: dict, wall_exclusion: float, project_classical: bool = False) -> dict:
    """One row per (point, fitted shell, seed) for the per-seed likelihood.

    ``S`` is the squared deviation of the seed's shell mean from the mean of the
    other seeds, ``v_ind`` its variance for the independent-particle base,
    ``v_s + sum_o v_o / (n - 1)**2``.  Both ``S`` and ``dof`` carry the weight
    ``(n - 1) / n``, so that the ``n`` correlated deviations of a point count as
    the ``n - 1`` degrees of freedom it has (a pseudo-likelihood) and the pooled
    ratio of these rows is the mean pull.  ``v_model`` is the same with the current correction.  Unlike the
    pooled ratio, this weighs every run by its own stated variance, which
    differs by up to 10^3 between seeds of one point.  Other columns as
    :func:`shell_rows`.

    With ``project_classical`` the deviation is cleared of its classical
    component first, as in :func:`seed_pulls` (weights from the current model's
    variances), and ``S`` is divided by ``1 - h``; shells with leverage above
    ``MAX_LEVERAGE`` are dropped.
    """
    from kappamap.shellnoise import DEFAULT_CORRECTION
    cols = collections.defaultdict(list)
    for key in sorted(groups):
        runs = groups[key]
        n = len(runs)
        if n < 2:
            continue
        n_sh = min(len(r["d_r"]) for r in runs)
        ps = point_sums(runs, n_sh, "independent", None)
        f = np.nonzero(ps["dof"] > 0)[0]
        r_out = float(np.mean([r["r_out"] for r in runs]))
        m = ps["dev"][:, f]
        for name, corr in (("v_ind", None), ("v_model", DEFAULT_CORRECTION)):
            v = ps["var_each"][:, f] if corr is None else \
                ps["var_each"][:, f] * variance_factor(ps["x"][f], corr)
            cols[name].extend((v + (v.sum(0) - v) / (n - 1) ** 2).ravel().tolist())
        dev = m - (m.sum(0) - m) / (n - 1)
        keep = np.ones(dev.shape, bool)
        if project_classical:
            vm = ps["var_each"][:, f] * variance_factor(ps["x"][f], DEFAULT_CORRECTION)
            w = 1.0 / (vm + (vm.sum(0) - vm) / (n - 1) ** 2)
            dev, keep = project_out_classical(dev, w, ps["x"][f] * r_out, r_out)
        # weighted by (n - 1) / n, like the dof, so that the maximum-likelihood g is the mean pull
        cols["S"].extend(((n - 1) / n * dev**2).ravel().tolist())
        cols["keep"].extend(keep.ravel().tolist())
        cnt = np.mean([r["count"][:n_sh] for r in runs], 0)
        for s_i, r in enumerate(runs):
            for i, k in enumerate(f):
                cols["n_atoms"].append(key[0])
                cols["seed"].append(r["seed"])
                cols["dof"].append((n - 1) / n)
                cols["x"].append(float(ps["x"][k]))
                cols["d_cut"].append(float(r_out - wall_exclusion - ps["x"][k] * r_out))
                cols["rank_from_cut"].append(len(f) - 1 - i)
                cols["count"].append(float(cnt[k]))
                cols["pressure_over_k_n"].append(float(r.get("pressure_over_k_n", math.nan)))
    # the loops above run seed-major within a point, the same order as .ravel() of (seed, shell)
    out = {k: np.array(v) for k, v in cols.items()}
    keep = out.pop("keep").astype(bool)
    return {k: v[keep] for k, v in out.items()}


def leave_one_n_out(rows: dict, sizes: list, regions: dict | None = None) -> dict:
    """Held-out -log L per dof of the current g and of every candidate in ``SIZE_MODELS``.

    ``regions`` (name -> shell mask) adds the pooled ratio of those shells of each held-out size.
    """
    from kappamap.shellnoise import DEFAULT_CORRECTION
    models: dict = {"current": {"terms": ["x"], "coefficients": list(DEFAULT_CORRECTION)}}
    for name, terms in SIZE_MODELS.items():
        models[name] = {"terms": list(terms),
                        "coefficients": fit_log_g(rows, np.ones(len(rows["S"]), bool), terms).tolist()}
    held: dict = {name: {} for name in models}
    total = {name: 0.0 for name in models}
    for n in sizes:
        test = rows["n_atoms"] == n
        for name in models:
            if name == "current":
                v = rows["v_model"]
            else:
                c = fit_log_g(rows, ~test, SIZE_MODELS[name])
                v = rows["v_ind"] * np.exp(_design(rows, SIZE_MODELS[name]) @ c)
            nl = nll_per_dof(rows, test, v)
            held[name][str(n)] = {"nll_per_dof": nl, **pooled_ratio(rows, test, v),
                                  **{k: pooled_ratio(rows, test & sel, v) for k, sel in (regions or {}).items()}}
            total[name] += nl * float(np.sum(rows["dof"][test]))
    dof_all = float(np.sum(rows["dof"]))
    return {"models": models, "held_out": held,
            "total_nll_per_dof": {k: v / dof_all for k, v in total.items()},
            "total_nll_minus_current": {k: v - total["current"] for k, v in total.items()}}


def plasticity_link(groups: dict) -> dict:
    """Per N: rank correlation of a run's stated variance with its plastic activity, and pulls by it.

    For every run, ``v_rel`` is the median over the fitted shells of its
    independent-particle variance over the point's median seed, and
    ``d2min_rel`` its mean D2min over the point's median seed (both
    dimensionless).  Returns per N the Spearman correlation of the two and the
    mean per-seed pull (:func:`seed_pulls`) of the runs below and above the
    point's median D2min.
    """
    from scipy import stats
    pulls = seed_pulls(groups)
    out = {}
    for n in sorted({k[0] for k in groups}):
        v_rel, d_rel, pull = [], [], []
        for key in [k for k in sorted(groups) if k[0] == n]:
            runs = groups[key]
            n_sh = min(len(r["d_r"]) for r in runs)
            ps = point_sums(runs, n_sh, "independent", None)
            f = ps["dof"] > 0
            v = np.array([r["var_ind"][:n_sh][f] for r in runs])
            d2 = np.array([r.get("d2min_mean", math.nan) for r in runs])
            v_rel += np.median(v / np.median(v, 0), 1).tolist()
            d_rel += (d2 / np.median(d2)).tolist()
            pull += pulls[key]["pull"]
        v_rel, d_rel, pull = (np.asarray(a, dtype=float) for a in (v_rel, d_rel, pull))
        ok = np.isfinite(d_rel)
        if np.count_nonzero(ok) < 4:
            continue
        rho = stats.spearmanr(v_rel[ok], d_rel[ok])
        out[str(n)] = {"runs": int(np.count_nonzero(ok)), "spearman_v_vs_d2min": float(rho.statistic),
                       "p_value": float(rho.pvalue),
                       "mean_pull_d2min_below_median": float(np.mean(pull[ok & (d_rel < 1)])),
                       "mean_pull_d2min_above_median": float(np.mean(pull[ok & (d_rel > 1)])),
                       "v_rel_range": [float(np.min(v_rel)), float(np.max(v_rel))]}
    return out


def pull_summary(groups: dict, project_classical: bool = False) -> dict:
    """Per N, and per N and case: mean per-seed pull, its x bands, jackknife errors over the packings.

    The jackknife drops one seed number from every point of that N (both
    inflations of a packing go together).  Returns dimensionless pulls; 1 =
    correct.
    """
    pulls = seed_pulls(groups, project_classical=project_classical)
    bands_x = list(zip(X_BANDS[:-1], X_BANDS[1:]))

    def summarise(sel_pulls: dict) -> dict:
        allp = np.concatenate([v["pull"] for v in sel_pulls.values()])
        res = {"runs": int(len(allp)), "median": float(np.median(allp)), "mean": float(np.mean(allp)),
               "max": float(np.max(allp)), "above_2": int(np.count_nonzero(allp > 2)),
               "above_3": int(np.count_nonzero(allp > 3)), "by_x_band": {}}
        for lo, hi in bands_x:
            z = np.concatenate([np.asarray(v["shell_pull"])[:, (np.asarray(v["x"]) >= lo)
                                                              & (np.asarray(v["x"]) < hi)].ravel()
                                for v in sel_pulls.values()])
            z = z[np.isfinite(z)]
            res["by_x_band"][f"{lo:g}-{hi:g}"] = {
                "mean_pull": float(np.mean(z)) if len(z) else math.nan,
                "median_pull": float(np.median(z)) if len(z) else math.nan, "values": int(len(z))}
        return res

    def jk(vals) -> float:
        v = np.asarray(vals, dtype=float)
        v = v[np.isfinite(v)]
        return float(math.sqrt((len(v) - 1) / len(v) * np.sum((v - v.mean()) ** 2))) if len(v) > 1 else math.nan

    out: dict = {}
    for n in sorted({k[0] for k in pulls}):
        subsets = {"all": [k for k in pulls if k[0] == n]}
        for k in subsets["all"]:
            subsets.setdefault(case_label(k[1], k[2]), []).append(k)
        res: dict = {}
        for name, keys in subsets.items():
            t = summarise({k: pulls[k] for k in keys})
            seeds = sorted({r["seed"] for k in keys for r in groups[k]})
            t["seeds"] = len(seeds)
            if len(seeds) >= 3:
                est = collections.defaultdict(list)
                for drop in seeds:
                    sub = {k: [r for r in groups[k] if r["seed"] != drop] for k in keys}
                    jp = seed_pulls({k: v for k, v in sub.items() if len(v) >= 2},
                                    project_classical=project_classical)
                    if not jp:
                        continue
                    js = summarise(jp)
                    est["mean"].append(js["mean"])
                    for b, row in js["by_x_band"].items():
                        est[b].append(row["mean_pull"])
                t["mean_jackknife_error"] = jk(est["mean"])
                for b in t["by_x_band"]:
                    t["by_x_band"][b]["jackknife_error"] = jk(est[b])
            res[name] = t
        out[str(n)] = {**res.pop("all"), "by_case": res}
    return out


def size_analysis(groups: dict, wall_exclusion: float) -> dict:
    """Per-N validation of the current error model, and leave-one-N-out comparison of corrections."""
    rows = shell_rows(groups, wall_exclusion)
    sizes = sorted(set(rows["n_atoms"].tolist()))
    cases = sorted(set(zip(rows["k_n"].tolist(), rows["phi"].tolist())))
    regions = {
        "innermost_fitted": rows["rank_from_centre"] == 0,
        "second_fitted": rows["rank_from_centre"] == 1,
        "middle": (rows["rank_from_centre"] >= 2) & (rows["rank_from_cut"] >= 3),
        "third_from_cut": rows["rank_from_cut"] == 2,
        "second_from_cut": rows["rank_from_cut"] == 1,
        "cut_shell": rows["rank_from_cut"] == 0,
    }
    out: dict = {"sizes": sizes, "regions": {
        "innermost_fitted": "the innermost fitted shell", "second_fitted": "the next one",
        "middle": "every other shell", "third_from_cut": "the third fitted shell from the wall exclusion",
        "second_from_cut": "the second", "cut_shell": "the partial shell next to the wall exclusion"}}
    per_n = {}
    for n in sizes:
        at = rows["n_atoms"] == n
        shells = {}
        for k in sorted(set(rows["shell"][at].tolist())):
            sel = at & (rows["shell"] == k)
            shells[f"{k}-{k + 1}"] = {**pooled_ratio(rows, sel),
                                      "r_mean": float(np.mean(rows["r_mean"][sel])),
                                      "x": float(np.mean(rows["x"][sel])),
                                      "d_cut": float(np.mean(rows["d_cut"][sel])),
                                      "count": float(np.mean(rows["count"][sel]))}
        by_case = {}
        for kn, ph in cases:
            c = at & (rows["k_n"] == kn) & (rows["phi"] == ph)
            if not np.any(c):
                continue
            by_case[case_label(kn, ph)] = {
                "all": pooled_ratio(rows, c),
                **{f"inflation_{i:g}": pooled_ratio(rows, c & (rows["inflation"] == i))
                   for i in sorted(set(rows["inflation"][c].tolist()))},
                **{name: pooled_ratio(rows, c & r) for name, r in regions.items()},
                "seeds": int(np.max(rows["seeds"][c])),
                "pressure_over_k_n": float(np.mean(rows["pressure_over_k_n"][c])),
            }
        bands = {}
        for lo, hi in zip(X_BANDS[:-1], X_BANDS[1:]):
            b = at & (rows["x"] >= lo) & (rows["x"] < hi)
            bands[f"{lo:g}-{hi:g}"] = {"all": pooled_ratio(rows, b), **{
                f"inflation_{i:g}": pooled_ratio(rows, b & (rows["inflation"] == i))
                for i in sorted(set(rows["inflation"][at].tolist()))}}
        per_n[str(n)] = {
            "all": pooled_ratio(rows, at),
            "by_x_band": bands,
            "r_out": float(np.mean(rows["r_out"][at])),
            "independent_particle_all": pooled_ratio(rows, at, rows["v_ind"]),
            "by_region": {name: pooled_ratio(rows, at & r) for name, r in regions.items()},
            "by_inflation": {f"{i:g}": pooled_ratio(rows, at & (rows["inflation"] == i))
                             for i in sorted(set(rows["inflation"][at].tolist()))},
            "by_case": by_case,
            "shells": shells,
        }
    # jackknife over the packings of each size (a seed dropped from every point and
    # inflation of that N): the honest error of a band's ratio, since the two
    # inflations of one packing and its neighbouring shells are not independent
    for n in sizes:
        keys_n = [k for k in groups if k[0] == n]
        seeds = sorted({r["seed"] for k in keys_n for r in groups[k]})
        if len(seeds) < 3:
            continue
        est: dict = collections.defaultdict(list)
        for drop in seeds:
            sub = {k: [r for r in groups[k] if r["seed"] != drop] for k in keys_n}
            sub = {k: v for k, v in sub.items() if len(v) >= 2}
            jr = shell_rows(sub, wall_exclusion)
            one = np.ones(len(jr["S"]), bool)
            est["all"].append(pooled_ratio(jr, one)["ratio"])
            for lo, hi in zip(X_BANDS[:-1], X_BANDS[1:]):
                est[f"band {lo:g}-{hi:g}"].append(pooled_ratio(jr, (jr["x"] >= lo) & (jr["x"] < hi))["ratio"])
            pos = {"innermost_fitted": jr["rank_from_centre"] == 0, "second_fitted": jr["rank_from_centre"] == 1,
                   "middle": (jr["rank_from_centre"] >= 2) & (jr["rank_from_cut"] >= 3),
                   "third_from_cut": jr["rank_from_cut"] == 2, "second_from_cut": jr["rank_from_cut"] == 1,
                   "cut_shell": jr["rank_from_cut"] == 0}
            for name, sel in pos.items():
                est[f"region {name}"].append(pooled_ratio(jr, sel)["ratio"])
        m = len(seeds)

        def jk(vals):
            v = np.asarray(vals, dtype=float)
            v = v[np.isfinite(v)]
            return float(math.sqrt((len(v) - 1) / len(v) * np.sum((v - v.mean()) ** 2))) if len(v) > 1 else math.nan

        t = per_n[str(n)]
        t["all"]["jackknife_error"] = jk(est["all"])
        t["jackknife_packings"] = m
        for lo, hi in zip(X_BANDS[:-1], X_BANDS[1:]):
            t["by_x_band"][f"{lo:g}-{hi:g}"]["all"]["jackknife_error"] = jk(est[f"band {lo:g}-{hi:g}"])
        for name in regions:
            t["by_region"][name]["jackknife_error"] = jk(est[f"region {name}"])
    out["per_n"] = per_n
    # leave-one-N-out comparison: the current g (nothing fitted), and each candidate fitted
    # by maximum likelihood on the other sizes, judged on the size left out
    out["leave_one_n_out"] = {
        **leave_one_n_out(rows, sizes, {"cut_shell": regions["cut_shell"], "inner": regions["innermost_fitted"]}),
        "note": "-log L of the scaled chi-square, up to a constant; differences in the total "
                "(summed over dof, not per dof) are log-likelihood units: 2 x difference is "
                "comparable with a chi-square of the number of extra terms",
    }
    out["leave_one_n_out_per_seed"] = leave_one_n_out(pull_rows(groups, wall_exclusion), sizes)
    out["leave_one_n_out_per_seed"]["note"] = ("the same comparison with the per-seed likelihood of "
                                               "pull_rows: every run weighed by its own stated variance")
    out["leave_one_n_out_per_seed_projected"] = leave_one_n_out(
        pull_rows(groups, wall_exclusion, project_classical=True), sizes)
    out["leave_one_n_out_per_seed_projected"]["note"] = (
        "the per-seed comparison on the deviations with the classical profile projected out "
        "(pull_rows with project_classical=True): the part of the scatter a fit with a free amplitude sees")
    pulls = seed_pulls(groups)
    out["seed_pulls"] = [{"n_atoms": k[0], "k_n": k[1], "phi": k[2], "inflation": k[3], **v}
                         for k, v in pulls.items()]
    out["plasticity_link"] = plasticity_link(groups)
    out["seed_pull_summary"] = pull_summary(groups)
    out["seed_pull_summary_projected"] = pull_summary(groups, project_classical=True)
    out["seed_pull_summary_projected_note"] = (
        "pulls of the part of each seed's deviation that the classical profile cannot absorb "
        "(seed_pulls with project_classical=True); 1 = correct")
    out["rows"] = {k: v.tolist() for k, v in rows.items()}
    return out


def print_size_table(res: dict) -> None:
    print("\n== seed variance / stated variance of the current error model, per N ==")
    names = list(res["regions"])
    print(f"{'N':>6} {'r_out':>6} {'dof':>5} {'all':>6} {'ind':>6} " + " ".join(f"{n[:10]:>10}" for n in names))
    for n, t in res["per_n"].items():
        print(f"{n:>6} {t['r_out']:>6.2f} {t['all']['dof']:>5.0f} {t['all']['ratio']:>6.2f} "
              f"{t['independent_particle_all']['ratio']:>6.2f} "
              + " ".join(f"{t['by_region'][k]['ratio']:>6.2f}({t['by_region'][k]['dof']:>3.0f})" for k in names))
        for case, c in t["by_case"].items():
            infl = " ".join(f"+{k[10:]}%: {v['ratio']:.2f}" for k, v in c.items() if k.startswith("inflation_"))
            print(f"{'':>6} {case:<22} seeds {c['seeds']} P/k_n {c['pressure_over_k_n']:.2e} "
                  f"all {c['all']['ratio']:.2f} ({c['all']['dof']:.0f}) {infl} "
                  f"cut {c['cut_shell']['ratio']:.2f} inner {c['innermost_fitted']['ratio']:.2f}")
    print("\nby x = r_mean / r_out band: ratio (dof)")
    for n, t in res["per_n"].items():
        print(f"{n:>6} " + " ".join(f"{b:>8}: {v['all']['ratio']:.2f} ({v['all']['dof']:.0f}) "
                                    f"+-{v['all'].get('jackknife_error', math.nan):.2f}"
                                    for b, v in t["by_x_band"].items())
              + f"   all {t['all']['ratio']:.2f} +-{t['all'].get('jackknife_error', math.nan):.2f} (jackknife)")
        print(f"{'':>6} regions: " + " ".join(f"{k}: {v['ratio']:.2f}+-{v.get('jackknife_error', math.nan):.2f}"
                                             for k, v in t["by_region"].items()))
    for key, title in (("seed_pull_summary", "per-seed pull (mean over fitted shells of deviation^2 / "
                                              "own stated variance; 1 = correct)"),
                       ("seed_pull_summary_projected", "the same with the classical profile projected out "
                                                        "of each deviation (what a free amplitude cannot absorb)")):
        print("\n" + title)
        for n, t in res[key].items():
            for label, c in (("all", t), *t["by_case"].items()):
                print(f"{n if label == 'all' else '':>6} {label:<22} runs {c['runs']:>3} seeds {c['seeds']} "
                      f"mean {c['mean']:.2f} +-{c.get('mean_jackknife_error', math.nan):.2f} "
                      f"median {c['median']:.2f} max {c['max']:.2f} > 3: {c['above_3']}  by x band: "
                      + " ".join(f"{b}: {v['mean_pull']:.2f}+-{v.get('jackknife_error', math.nan):.2f}"
                                 for b, v in c["by_x_band"].items()))
    print("\nstated variance against plastic activity (mean D2min), each over the point's median seed")
    for n, t in res["plasticity_link"].items():
        print(f"{n:>6} runs {t['runs']:>3} Spearman {t['spearman_v_vs_d2min']:+.2f} (p {t['p_value']:.1g}) "
              f"v_rel {t['v_rel_range'][0]:.2g}-{t['v_rel_range'][1]:.2g}  mean pull: D2min below median "
              f"{t['mean_pull_d2min_below_median']:.2f}, above {t['mean_pull_d2min_above_median']:.2f}")
    lo = res["leave_one_n_out"]
    print("\nleave-one-N-out: held-out -log L per dof (lower is better), and pooled ratio")
    print(f"{'model':>20} " + " ".join(f"{n:>14}" for n in res["per_n"]) + "   total-current")
    for name, h in lo["held_out"].items():
        print(f"{name:>20} " + " ".join(f"{h[n]['nll_per_dof']:>7.3f} {h[n]['ratio']:>5.2f}" for n in res["per_n"])
              + f"   {lo['total_nll_minus_current'][name]:+.1f}")
    for name, m in lo["models"].items():
        print(f"{name:>20} {m['terms']} {np.round(m['coefficients'], 3).tolist()}")
    for key, title in (("leave_one_n_out_per_seed", "per-seed likelihood (every run weighed by its own variance)"),
                       ("leave_one_n_out_per_seed_projected", "per-seed likelihood, classical profile projected out")):
        lo = res[key]
        print(f"\nleave-one-N-out, {title}: held-out -log L per dof, mean pull")
        for name, h in lo["held_out"].items():
            print(f"{name:>20} " + " ".join(f"{h[n]['nll_per_dof']:>7.3f} {h[n]['ratio']:>5.2f}"
                                            for n in res["per_n"])
                  + f"   {lo['total_nll_minus_current'][name]:+.1f}")
        for name, m in lo["models"].items():
            print(f"{name:>20} {m['terms']} {np.round(m['coefficients'], 3).tolist()}")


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
    ap.add_argument("--runs", type=Path, required=True, nargs="+",
                    help="the sweep's results/runs directory (with --by-n: one or more)")
    ap.add_argument("--config", type=Path, default=HERE / "seed_scatter.yaml")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "seed_scatter.json")
    ap.add_argument("--wall-exclusion", type=float, nargs="+", default=[0.0, 1.4],
                    help="wall exclusions to compare [lj length]")
    ap.add_argument("--degree", type=int, default=2,
                    help="degree of the polynomial of log g(x) in the tables")
    ap.add_argument("--by-n", action="store_true",
                    help="per-N validation of the current error model and leave-one-N-out "
                         "comparison of corrections (default output seed_scatter_by_n.json)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="pickle of the rebuilt profiles' features, reused by later calls")
    ap.add_argument("--figure-only", action="store_true",
                    help="redraw the figure from the JSON written by an earlier run")
    args = ap.parse_args(argv)
    args.command = command_line(__file__, argv)  # recorded in the results file
    if args.figure_only:
        saved = json.loads(args.out.read_text())["by_wall_exclusion"]
        figure({f"wall exclusion {k} lj length": v for k, v in saved.items()}, args.out.with_suffix(".png"))
        return 0
    CORRECTION_DEGREE = args.degree
    if args.by_n:
        return main_by_n(args)
    results = {}
    payload: dict = {
        "command": args.command,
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
        groups = collect(args.runs[0], wx, args.cache)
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


def main_by_n(args: argparse.Namespace) -> int:
    """``--by-n``: one results file with the per-N tables for every wall exclusion asked."""
    out = args.out if args.out != HERE / "results" / "seed_scatter.json" else \
        HERE / "results" / "seed_scatter_by_n.json"
    payload: dict = {
        "command": args.command,
        "commit": git_commit(),
        "runs": [str(r) for r in args.runs],
        "error_model": ERROR_MODEL,
        "ratio_definition": "sum_p S_pk / v_pk / sum_p (n_p - 1) over the rows selected; S = seed "
                            "scatter of the shell mean (shifted to the point's mean abscissa with the "
                            "classical profile), v = mean stated variance of the point's seeds; "
                            "1 = correct; sampling_error = sqrt(2 / dof), an underestimate where "
                            "the two inflations of one packing are pooled (they share its disorder)",
        "units": "r_mean, d_cut, r_out in lj length; ratios, x = r_mean / r_out, counts dimensionless",
        "by_wall_exclusion": {},
    }
    for wx in args.wall_exclusion:
        groups = {}
        for runs_dir in args.runs:
            for key, runs in collect(runs_dir, wx, args.cache).items():
                groups.setdefault(key, []).extend(runs)
        res = size_analysis(groups, wx)
        res["points"] = [dict(n_atoms=k[0], k_n=k[1], phi=k[2], inflation=k[3], seeds=len(groups[k]),
                              protocols=sorted({r["protocol"] for r in groups[k]}),
                              lammps_version=sorted({r.get("lammps_version", "") for r in groups[k]}))
                         for k in sorted(groups)]
        print(f"\n##### wall exclusion {wx:g} lj length")
        print_size_table(res)
        payload["by_wall_exclusion"][f"{wx:g}"] = res
    write_results(out, payload)
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
