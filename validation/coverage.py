"""Coverage of the kappa interval on real noise: diagnosis and two independent injection tests.

Test 1, **surrogates** (:mod:`kappamap.surrogates`): a real run's cleaned,
sign-flipped residual plus a known truth, profiled with the error model and
fitted with the GLS fit.  Run for the sign-flip blocks given by ``--blocks``
(``none``: one sign per angular sector for all shells; ``m``: a sign per
sector and per block of ``m`` shells).

Test 2, **seed scatter** (the ground truth): per parameter point, each seed's
shell-mean deviation from the point's seed mean, times sqrt(n / (n - 1)),
plus a known truth averaged over that seed's own particles, fitted with that
run's own covariance ``d_r_cov``.  Each seed's own classical fit (amplitude by
GLS) is taken off its shell means before the mean over seeds is formed, so the
seed-to-seed scatter of the amplitude (a nuisance that the fit absorbs) is not
counted as noise.  Every deviation is used with both signs (the noise is
symmetric), and a joint fit of all seeds of a point is made with random signs
per seed.  ``--joint-subsets K[,K...]`` adds joint fits of K seeds drawn at
random from the points that have more than K: their deviations are from the
mean of all the point's seeds, so the K of a null are nearly independent
(correlation -1/(n-1)), unlike the n deviations of an n-seed point, which sum
to zero and, with n = 3, give only 4 distinct sign patterns.  ``--centre median``
(a diagnostic, not the null of the docs' tables) takes each seed's deviation from the
median of the other seeds instead, scaled to unit variance for normal noise, so that
one packing far off is not spread into the deviations of all the others.

The choice of the sign-flip block: the surrogates' inter-shell correlations of
the shell means are compared with the seeds' (both in units of the error
model), on fold 0 of the packings (seeds alternating by rank within every
packing point); the block with the closest lag-1 to lag-3 correlations is
chosen there, and its coverage is quoted on fold 1 (out of fold).  The residuals' cleaning
degree is chosen per size from the seeds as in ``calibrate.py`` (``--l-remove auto``,
:func:`calibrate.choose_cleaning`) before any surrogate is fitted.

Run (writes validation/results/coverage_n<N>.json, one file per N in the runs):

    .venv/bin/python validation/coverage.py --runs RUNS_DIR [--per-run 3] [--blocks none,1,2,3]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

from kappamap.fit import fit_dataset, fit_joint, profile_input
from kappamap.models import classical_basis
from kappamap.profile import DEFAULT_WALL_EXCLUSION, profile_from_radial
from kappamap.shellnoise import DEFAULT_CORRECTION, variance_factor
from kappamap.surrogates import classical_amplitude, classical_truth, screened_truth, surrogate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import (KAPPAS, L_REMOVE_HELP, binomial, choose_cleaning, is_match, load_run,  # noqa: E402
                       parse_l_remove, shell_means)
from common import (command_line, find_runs, git_commit, packing_folds, point_coordinates,  # noqa: E402
                    point_label, point_of, shown_path, write_results)
from seed_scatter import SIZE_TERMS  # noqa: E402

HERE = Path(__file__).resolve().parent
#: the terms of seed_scatter.SIZE_TERMS that x = r_mean / r_out, N and P/k_n determine (--variance-model)
VARIANCE_MODEL_TERMS = {name: SIZE_TERMS[name] for name in (
    "x", "x2", "log_n", "log_p", "x_times_log_n", "x2_times_log_n", "log_n_times_log_p")}
LAGS = (1, 2, 3)
#: options of every fit (set from the command line)
FIT_OPTIONS: dict = {}


def parse_block(text: str) -> int | None:
    return None if text.strip().lower() == "none" else int(text)


def padded(rows: list[np.ndarray]) -> np.ndarray:
    """Rows of unequal length (runs whose r_out differ have different shell counts) as one NaN-padded array."""
    out = np.full((len(rows), max(len(r) for r in rows)), np.nan)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def fit_row(fr, kappa_true: float, **extra) -> dict:
    return {"kappa_true": kappa_true, "response": fr.response, "delta_bic": fr.delta_bic, "kappa": fr.kappa,
            "kappa2": fr.kappa2, "kappa_lo": fr.kappa_lo, "kappa_hi": fr.kappa_hi,
            "kappa_at_bound": bool(fr.kappa_at_bound), "snr": fr.snr, "error_scale": fr.error_scale,
            "chi2_red_screened": fr.chi2_red_screened, "dilation_tau2": fr.dilation_tau2,
            "shell_scale_max": fr.shell_scale_max,
            "kappa_jackknife_err": fr.kappa_jackknife_err, "n_seeds_used": fr.n_seeds_used,
            "kappa_heterogeneity_q": fr.kappa_heterogeneity_q, "kappa_heterogeneity_p": fr.kappa_heterogeneity_p,
            **extra}


def pull(f: dict) -> float:
    """(kappa_hat - kappa_true) / half-width on the truth's side; |pull| <= 1 means covered."""
    d = f["kappa"] - f["kappa_true"]
    hw = (f["kappa_hi"] - f["kappa"]) if d < 0 else (f["kappa"] - f["kappa_lo"])
    if not (math.isfinite(hw) and math.isfinite(d)):
        return math.nan
    return d / hw if hw > 0 else (0.0 if d == 0 else math.copysign(math.inf, d))


def summary(fs: list[dict]) -> dict:
    """Coverage, side of the misses, pull statistics and bias against width of screened-truth fits."""
    fs = [f for f in fs if math.isfinite(f["kappa_lo"]) and math.isfinite(f["kappa_hi"])]
    if not fs:
        return {"n": 0}
    n = len(fs)
    below = sum(f["kappa_true"] < f["kappa_lo"] for f in fs)
    above = sum(f["kappa_true"] > f["kappa_hi"] for f in fs)
    p = np.array([pull(f) for f in fs])
    p = p[np.isfinite(p)]
    err = np.array([f["kappa"] - f["kappa_true"] for f in fs])
    width = np.array([f["kappa_hi"] - f["kappa_lo"] for f in fs])
    out = {"n": n, "coverage": binomial(n - below - above, n),
           "truth_below_interval": below / n, "truth_above_interval": above / n,
           "pull_median": float(np.median(p)) if len(p) else math.nan,
           "pull_robust_sd": float(1.4826 * np.median(np.abs(p - np.median(p)))) if len(p) else math.nan,
           "expected_coverage_from_pull_sd": (float(math.erf(1 / (math.sqrt(2) * 1.4826 * np.median(
               np.abs(p - np.median(p)))))) if len(p) else math.nan),
           "kappa_error_mean": float(np.mean(err)), "kappa_error_median": float(np.median(err)),
           "half_width_median": float(np.median(width) / 2),
           "anomalous": binomial(sum(f["response"] == "anomalous" for f in fs), n)}
    if n >= 9:  # bias against width: mean error in the width terciles
        cuts = np.quantile(width, [1 / 3, 2 / 3])
        out["kappa_error_by_width_tercile"] = [
            {"width_max": float(w_hi), "kappa_error_mean": float(np.mean(err[sel])),
             "coverage": float(np.mean(np.abs(np.array([pull(f) for f in np.array(fs)[sel]])) <= 1))}
            for w_hi, sel in ((cuts[0], width <= cuts[0]), (cuts[1], (width > cuts[0]) & (width <= cuts[1])),
                              (float(width.max()), width > cuts[1]))]
    return out


def report(fits: list[dict]) -> dict:
    """Summaries by truth, and for screened truth split by kappa, inflation, point and fold."""
    out: dict = {}
    classical = [f for f in fits if f["kappa_true"] == 0]
    if classical:
        resp = collections.Counter(f["response"] for f in classical)
        out["classical"] = {"n": len(classical), "responses": dict(resp),
                            "false_anomalous": binomial(resp.get("anomalous", 0), len(classical))}
    screened = [f for f in fits if f["kappa_true"] > 0]
    out["screened_all"] = summary(screened)
    for split in ("kappa_true", "inflation", "point", "fold"):
        groups = collections.defaultdict(list)
        for f in screened:
            groups[f[split]].append(f)
        out[f"by_{split}"] = {str(k): summary(v) for k, v in sorted(groups.items())}
    return out


def pooled_lag_correlation(vectors: list[np.ndarray], lags=LAGS) -> list[float]:
    """Mean correlation at each lag of vectors already scaled to unit stated variance, pooled."""
    out = []
    for lag in lags:
        num = den_a = den_b = 0.0
        for v in vectors:
            a, b = v[:, :-lag], v[:, lag:]
            ok = np.isfinite(a) & np.isfinite(b)
            num += float(np.sum(np.where(ok, a * b, 0)))
            den_a += float(np.sum(np.where(ok, a * a, 0)))
            den_b += float(np.sum(np.where(ok, b * b, 0)))
        out.append(num / math.sqrt(den_a * den_b) if den_a > 0 and den_b > 0 else math.nan)
    return out


def load_variance_model(path: Path, name: str, fit: str = "leave_one_n_out_per_seed_projected",
                        wall_exclusion: float = DEFAULT_WALL_EXCLUSION) -> dict:
    """A candidate ``log g`` of ``seed_scatter.py --by-n``: its terms and coefficients (constant first).

    Read from that script's results file (``by_wall_exclusion.<wx>.<fit>.models.<name>``), so no
    coefficient is typed here.
    """
    sizes = json.loads(Path(path).read_text())["by_wall_exclusion"][f"{wall_exclusion:g}"]
    model = sizes[fit]["models"][name]
    unknown = [t for t in model["terms"] if t not in VARIANCE_MODEL_TERMS]
    if unknown:
        raise ValueError(f"variance model {name}: terms {unknown} need more than x, N and P/k_n")
    return {"name": name, "fit": fit, "file": shown_path(path), "terms": list(model["terms"]),
            "coefficients": [float(c) for c in model["coefficients"]]}


def rescale_variance(real: xr.Dataset, n_atoms: int, pressure_over_k_n: float, model: dict) -> xr.Dataset:
    """The profile with each shell's variance multiplied by ``g_model / g_current`` (a candidate error model).

    ``g_current`` is the profile's own correction (``kappamap.shellnoise.DEFAULT_CORRECTION``, a
    function of x = r_mean / r_out); ``g_model = exp(c0 + sum_i c_i term_i)`` with the terms of
    ``seed_scatter.SIZE_TERMS`` evaluated at x, N and P/k_n (dimensionless).  ``d_r_cov`` becomes
    ``D C D`` with ``D = diag(sqrt(ratio))``, so the correlations stay; ``d_r_sem`` follows.
    """
    if not (n_atoms > 0 and math.isfinite(pressure_over_k_n) and pressure_over_k_n > 0):
        raise ValueError(f"a candidate error model needs N and P/k_n, got {n_atoms} and {pressure_over_k_n}")
    x = real["r_mean"].to_numpy() / float(real.attrs["r_out"])
    rows = {"x": x, "n_atoms": np.full_like(x, float(n_atoms)),
            "pressure_over_k_n": np.full_like(x, float(pressure_over_k_n))}
    c = model["coefficients"]
    log_g = c[0] + sum(ci * VARIANCE_MODEL_TERMS[t](rows) for ci, t in zip(c[1:], model["terms"]))
    ratio = np.exp(log_g) / variance_factor(x, DEFAULT_CORRECTION)
    root = np.sqrt(np.where(np.isfinite(ratio), ratio, 1.0))
    out = real.copy()
    out["d_r_cov"] = (real["d_r_cov"].dims, real["d_r_cov"].to_numpy() * np.outer(root, root))
    out["d_r_sem"] = (real["d_r_sem"].dims, real["d_r_sem"].to_numpy() * root)
    out.attrs["variance_model"] = f"{model['name']} ({model['fit']}), ratio to the profile's g applied"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="a directory holding run directories (any layout)")
    ap.add_argument("--out", default=str(HERE / "results" / "coverage_n{n_atoms}.json"),
                    help="output path; {n_atoms} is replaced by N")
    ap.add_argument("--per-run", type=int, default=3, help="surrogates per run, truth and block")
    ap.add_argument("--check-per-run", type=int, default=24, help="surrogates per run for the correlation check")
    ap.add_argument("--blocks", default="none,1,2,3", help="sign-flip blocks in shells (none: whole radius)")
    ap.add_argument("--joint-replicas", type=int, default=16, help="joint seed-scatter fits per point and truth")
    ap.add_argument("--joint-subsets", type=lambda t: [int(x) for x in t.split(",") if x], default=[],
                    help="also joint fits of K seeds drawn from points with more than K (comma-separated K)")
    ap.add_argument("--seed", type=int, default=20261217)
    ap.add_argument("--dilation-nuisance", choices=("0", "1", "default"), default="default",
                    help="fit with (1) or without (0) a free dilation c r per seed (default: the fit's default)")
    ap.add_argument("--dilation-scatter", choices=("0", "1", "default"), default="default",
                    help="joint fits with (1) or without (0) the between-seed dilation variance (default: the fit's)")
    ap.add_argument("--shell-scatter", choices=("0", "1", "default"), default="default",
                    help="joint fits with (1) or without (0) the seeds' between-seed variance of each shell")
    ap.add_argument("--centre", choices=("mean", "median"), default="mean",
                    help="seed-scatter deviations from the mean of all seeds (the null) or from the median of the "
                         "other seeds (a diagnostic: one packing far off is not spread into the others)")
    ap.add_argument("--seeds-agree-check", choices=("0", "1", "default"), default="default",
                    help="joint fits with (1) or without (0) the test that the seeds agree on kappa")
    ap.add_argument("--seed-scatter-only", action="store_true",
                    help="only test 2 (seed scatter, single and joint); no surrogates")
    ap.add_argument("--l-remove", default="auto",
                    help=L_REMOVE_HELP + ", for the surrogate test (calibrate.choose_cleaning)")
    ap.add_argument("--variance-model", default=None,
                    help="refit the seed-scatter nulls (with --seed-scatter-only) with a candidate error model of "
                         "seed_scatter.py --by-n (a model name of its results file, e.g. x_log_n_by_log_p) "
                         "instead of the profile's own")
    ap.add_argument("--variance-model-file", type=Path, default=HERE / "results" / "seed_scatter_by_n.json",
                    help="the seed_scatter.py --by-n results file the candidate is read from")
    args = ap.parse_args(argv)
    args.command = command_line(__file__, argv)  # recorded in the results file
    if args.variance_model and not args.seed_scatter_only:
        ap.error("--variance-model rescales the real runs' errors, which only the seed-scatter nulls use: "
                 "add --seed-scatter-only")
    args.l_remove_match = is_match(args.l_remove)
    args.l_remove = parse_l_remove(args.l_remove)
    variance_model = (load_variance_model(args.variance_model_file, args.variance_model)
                      if args.variance_model else None)
    args.variance_model_used = variance_model or "the profile's own (kappamap.shellnoise)"
    global FIT_OPTIONS
    # each "0" / "1" switch sets its fit option; "default" leaves the fit's own default
    switches = {"dilation_nuisance": "dilation_nuisance", "dilation_scatter": "dilation_scatter_variance",
                "shell_scatter": "shell_scatter_variance", "seeds_agree_check": "seeds_agree_check"}
    FIT_OPTIONS = {option: getattr(args, arg) == "1" for arg, option in switches.items()
                   if getattr(args, arg) != "default"}
    blocks = [] if args.seed_scatter_only else [parse_block(b) for b in args.blocks.split(",")]
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    wx = DEFAULT_WALL_EXCLUSION
    runs = []
    for run_dir in find_runs(args.runs):
        record, rd = load_run(run_dir)
        r_out = float(record["derived"]["r_out"])
        edges = np.arange(math.ceil(r_out) + 1, dtype=float)
        keep = rd.r <= r_out - wx
        real = profile_from_radial(rd, r_out, slab_half_width=None, wall_exclusion=wx)
        if variance_model:
            real = rescale_variance(real, int(record["parameters"]["n_atoms"]),
                                    float(record.get("pack", {}).get("pressure_over_k_n", math.nan)), variance_model)
        fr = fit_dataset(real, **FIT_OPTIONS)
        # the surrogate test's residual is cleaned per size in study() (choose_cleaning); the classical
        # amplitude of the truths is the one clean_residual subtracts
        residual, amp = None, classical_amplitude(rd.r, rd.d_r, r_out, r_min=rd.r_in)
        bc = shell_means(type("R", (), {"r": rd.r, "d_r": classical_basis(rd.r, r_out)})(), edges, keep)
        runs.append({"dir": run_dir, "record": record, "seed": record["parameters"]["seed"], "rd": rd, "r_out": r_out, "edges": edges, "keep": keep,
                     "real": real, "amp_gls": fr.amplitude_classical, "residual": residual, "amp": amp, "bc": bc,
                     "point": point_of(record), "n_atoms": int(record["parameters"]["n_atoms"]),
                     "inflation": float(record["inflation"]["inflation_percent"])})
    for run, fold in zip(runs, packing_folds([r["record"] for r in runs])):
        run["fold"] = fold
        run["stated_sd"] = np.sqrt(np.diag(run["real"]["d_r_cov"].to_numpy()))
    print(f"{len(runs)} runs loaded, {time.time() - t0:.0f} s", flush=True)
    for n_atoms in sorted({r["n_atoms"] for r in runs}):
        out = study(args, [r for r in runs if r["n_atoms"] == n_atoms], blocks, rng, t0)
        write_results(Path(args.out.format(n_atoms=n_atoms)), out)
    return 0


@functools.lru_cache(maxsize=None)
def median_centre_scale(m: int, draws: int = 400_000) -> float:
    """Standard deviation of ``x - median(y_1..y_m)`` for independent unit normals (Monte Carlo, fixed seed)."""
    x = np.random.default_rng(m).standard_normal((draws, m + 1))
    return float(np.std(x[:, 0] - np.median(x[:, 1:], axis=1)))


def seed_deviations(runs: list[dict], centre: str = "mean") -> dict:
    """Per point: each seed's deviation of (shell means - own classical fit) from the seeds' centre.

    ``centre="mean"`` (the default null): from the mean of all the point's seeds, times
    sqrt(n / (n - 1)).  ``centre="median"`` (a diagnostic): from the median of the other
    seeds, divided by the standard deviation that has for normal noise, so that one packing
    far off is not spread into the deviations of all the others (it needs 3 or more seeds).
    """
    points = collections.defaultdict(list)
    for r in runs:
        points[r["point"]].append(r)
    for seeds in points.values():
        e = np.array([s["real"]["d_r"].to_numpy() - s["amp_gls"] * s["bc"] for s in seeds])
        n = len(seeds)
        if centre == "median":
            scale = median_centre_scale(n - 1) if n > 2 else math.nan
            for i, s in enumerate(seeds):
                with np.errstate(invalid="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # shells empty in every other seed
                    s["dev"] = ((e[i] - np.nanmedian(np.delete(e, i, axis=0), axis=0)) / scale if n > 2
                                else np.full_like(e[i], np.nan))
            continue
        with np.errstate(invalid="ignore"):
            mean = np.nanmean(e, axis=0) if n > 1 else np.full(e.shape[1], np.nan)
        for s, row in zip(seeds, e):
            s["dev"] = (row - mean) * math.sqrt(n / (n - 1)) if n > 1 else np.full_like(row, np.nan)
    return points


def false_anomalous_by_point(fits: list[dict]) -> dict:
    """Per point label: the fits on classical truth called anomalous."""
    return {pt: sum(f["response"] == "anomalous" for f in fits if f["kappa_true"] == 0 and f["point"] == pt)
            for pt in sorted({f["point"] for f in fits})}


def joint_subset_fits(points: dict, inputs_by_point: dict, size: int, replicas: int,
                      rng: np.random.Generator) -> list[dict]:
    """Joint fits of ``size`` seeds drawn from every point with more, each seed with a random sign.

    ``inputs_by_point[point][kappa]`` holds, seed by seed, the (sign, fit input) pairs of sign +1 then -1.
    """
    fits = []
    for point, seeds in points.items():
        if len(seeds) <= size:
            continue
        for kappa, pairs in inputs_by_point[point].items():
            plus, minus = pairs[0::2], pairs[1::2]
            for _ in range(replicas):
                chosen = rng.choice(len(seeds), size=size, replace=False)
                pick = rng.integers(2, size=size)
                chosen_inputs = [(plus if p == 0 else minus)[i][1] for i, p in zip(chosen, pick)]
                r_out = float(np.mean([seeds[i]["r_out"] for i in chosen]))
                r_in = float(np.mean([seeds[i]["rd"].r_in for i in chosen]))
                fits.append(fit_row(fit_joint(chosen_inputs, r_out, r_in, **FIT_OPTIONS), kappa,
                                    point=point_label(point), coordinates=point_coordinates(point),
                                    inflation=seeds[0]["inflation"], fold=-1,
                                    n_seeds=size, n_seeds_point=len(seeds),
                                    seeds=sorted(int(seeds[i]["seed"]) for i in chosen)))
    return fits


def study(args, runs: list[dict], blocks: list, rng: np.random.Generator, t0: float) -> dict:
    n_atoms = runs[0]["n_atoms"]
    points = seed_deviations(runs, args.centre)
    choice = None
    if blocks:  # the surrogates' cleaning degree, from the seeds (a single degree is used as given)
        for r in runs:
            r["seed_means"] = shell_means(r["rd"], r["edges"], r["keep"])
            r["model_var"] = r["stated_sd"] ** 2
        choice = choose_cleaning(runs, args.l_remove, args.check_per_run, args.seed, None,
                                 scaled_check=False, match=args.l_remove_match)
        print(f"N={n_atoms}: median surrogate / seed variance by l_remove "
              f"{ {l: round(v, 2) for l, v in choice['median_surrogate_over_seed'].items()} }: "
              f"l_remove = {choice['l_remove']}", flush=True)
    # 1. inter-shell correlation of the shell means: seeds against surrogates, per fold
    corr = {"seed": {}, "surrogates": {}}
    for fold in (0, 1):
        vec = [np.array([s["dev"] / s["stated_sd"] for s in seeds if s["fold"] == fold]) for seeds in points.values()]
        corr["seed"][f"fold{fold}"] = pooled_lag_correlation([v for v in vec if len(v)])
    for block in blocks:
        per_fold: dict = {0: [], 1: []}
        for r in runs:
            truth0 = classical_truth(r["amp"], r["r_out"])
            m = np.array([shell_means(surrogate(r["rd"], r["residual"], truth0, r["edges"], r["r_out"], rng,
                                                radial_block=block), r["edges"], r["keep"])
                          for _ in range(args.check_per_run)])
            per_fold[r["fold"]].append((m - m.mean(axis=0)) / r["stated_sd"])
        corr["surrogates"][str(block)] = {f"fold{f}": pooled_lag_correlation(v) for f, v in per_fold.items() if v}
    def mismatch(block: str, fold: int) -> float:
        a, b = corr["surrogates"][block][f"fold{fold}"], corr["seed"][f"fold{fold}"]
        return float(sum((x - y) ** 2 for x, y in zip(a, b)))
    chosen = min(corr["surrogates"], key=lambda b: mismatch(b, 0)) if blocks else None
    print(f"N={n_atoms}: seed lag correlations {np.round(corr['seed']['fold0'], 2)}, chosen block {chosen} "
          f"({time.time() - t0:.0f} s)", flush=True)

    # 2. test 1: surrogates, single-run fits
    sur_fits: dict = {str(b): [] for b in blocks}
    stated_ratio: list = []
    for n_run, r in enumerate(runs):
        d0 = r["amp"] * float(classical_basis(r["rd"].r_in, r["r_out"]))
        truths = [(0.0, classical_truth(r["amp"], r["r_out"]))] + [
            (k, screened_truth(k, d0, r["rd"].r_in, r["r_out"])) for k in KAPPAS]
        for block in blocks:
            for kappa, truth in truths:
                for _ in range(args.per_run):
                    sur = surrogate(r["rd"], r["residual"], truth, r["edges"], r["r_out"], rng, radial_block=block)
                    ds = profile_from_radial(sur, r["r_out"], slab_half_width=None, wall_exclusion=DEFAULT_WALL_EXCLUSION)
                    tags = dict(point=point_label(r["point"]), inflation=r["inflation"], fold=r["fold"])
                    sur_fits[str(block)].append(fit_row(fit_dataset(ds, **FIT_OPTIONS), kappa, **tags))
                    # the same surrogate with the error model of the real run whose noise it carries: its own
                    # estimate comes from the cleaned residual (its low-l patterns removed), whose smaller per-particle
                    # scatter the error model's correction was not calibrated on
                    if block == blocks[0] and kappa == 0:
                        stated_ratio.append(ds["d_r_sem"].to_numpy() ** 2 / r["real"]["d_r_sem"].to_numpy() ** 2)
                    ds_real = ds.copy()
                    ds_real["d_r_cov"], ds_real["d_r_sem"] = r["real"]["d_r_cov"], r["real"]["d_r_sem"]
                    sur_fits.setdefault(f"{block}, real-run errors", []).append(
                        fit_row(fit_dataset(ds_real, **FIT_OPTIONS), kappa, **tags))
        if n_run % 12 == 0:
            print(f"  surrogates: {n_run + 1}/{len(runs)} runs, {time.time() - t0:.0f} s", flush=True)

    # 3. test 2: seed scatter plus a known truth, own covariance; single runs (both signs) and joint fits
    seed_fits, joint_fits = [], []
    inputs_by_point: dict = {}
    for point, seeds in points.items():
        inputs = inputs_by_point[point] = {}
        for s in seeds:
            rd, r_out = s["rd"], s["r_out"]
            d0 = s["amp_gls"] * float(classical_basis(rd.r_in, r_out))
            for kappa in (0.0, *KAPPAS):
                truth = (classical_truth(s["amp_gls"], r_out) if kappa == 0
                         else screened_truth(kappa, d0, rd.r_in, r_out))
                t = shell_means(type("R", (), {"r": rd.r, "d_r": truth(rd.r)})(), s["edges"], s["keep"])
                for sign in (1.0, -1.0):
                    ds = s["real"].copy()
                    ds["d_r"] = ("r", t + sign * s["dev"])
                    seed_fits.append(fit_row(fit_dataset(ds, **FIT_OPTIONS), kappa, point=point_label(point),
                                             coordinates=point_coordinates(point),
                                             inflation=s["inflation"], fold=s["fold"], seed=s["seed"], sign=sign))
                    inputs.setdefault(kappa, []).append((sign, profile_input(ds)[0]))
        if len(seeds) < 2:
            continue
        r_out = float(np.mean([s["r_out"] for s in seeds]))
        r_in = float(np.mean([s["rd"].r_in for s in seeds]))
        for kappa, pairs in inputs.items():
            plus, minus = pairs[0::2], pairs[1::2]
            for _ in range(args.joint_replicas):
                pick = rng.integers(2, size=len(plus))
                chosen_inputs = [(plus if p == 0 else minus)[i][1] for i, p in enumerate(pick)]
                joint_fits.append(fit_row(fit_joint(chosen_inputs, r_out, r_in, **FIT_OPTIONS), kappa, point=point_label(point),
                                          coordinates=point_coordinates(point),
                                          inflation=seeds[0]["inflation"], fold=-1, n_seeds=len(seeds)))
    # their own generator (seeded by N), so adding subsets leaves every other draw as it was
    rng_subsets = np.random.default_rng([args.seed, n_atoms])
    subset_fits = {k: joint_subset_fits(points, inputs_by_point, k, args.joint_replicas, rng_subsets)
                   for k in args.joint_subsets}
    print(f"  seed-scatter tests done, {time.time() - t0:.0f} s", flush=True)

    # share of the whitened seed scatter along a homogeneous dilation d ~ c r (shell mean c r_mean), per point
    dilation_share = {}
    for point, seeds in points.items():
        along = total = 0.0
        for sd in seeds:
            ok = np.isfinite(sd["dev"]) & np.isfinite(sd["stated_sd"]) & (sd["real"]["count"].to_numpy() >= 10) & (
                sd["real"]["r_mean"].to_numpy() >= sd["rd"].r_in)
            if ok.sum() < 3:
                continue
            cov = sd["real"]["d_r_cov"].to_numpy()[np.ix_(ok, ok)]
            chol = np.linalg.cholesky(cov + 1e-12 * np.diag(np.diag(cov)))
            z = np.linalg.solve(chol, sd["dev"][ok])
            v = np.linalg.solve(chol, sd["real"]["r_mean"].to_numpy()[ok])
            along += float((z @ v) ** 2 / (v @ v))
            total += float(z @ z)
        dilation_share[point_label(point)] = along / total if total > 0 else math.nan

    # per seed: its pull at kappa = 0.5 (sign +) and its error scale on classical truth (sign +)
    per_seed: dict = collections.defaultdict(list)
    for f in seed_fits:
        if f["sign"] > 0 and f["kappa_true"] in (0.0, 0.5):
            key = "pull_kappa=0.5" if f["kappa_true"] == 0.5 else "error_scale_classical"
            per_seed[f["point"]].append((f["seed"], key, pull(f) if f["kappa_true"] == 0.5 else f["error_scale"]))
    per_seed_out = {pt: {k: [v for _, kk, v in rows if kk == k] for k in ("pull_kappa=0.5", "error_scale_classical")}
                    for pt, rows in per_seed.items()}

    out = {
        "command": args.command, "commit": git_commit(),
        "l_remove": choice["l_remove"] if choice else "none (no surrogates)",
        "l_remove_choice": choice,
        "seed_scatter_per_seed": per_seed_out,
        "seed_scatter_share_along_dilation": dilation_share,
        "fit_options": FIT_OPTIONS, "seed_scatter_centre": args.centre,
        "variance_model": args.variance_model_used, "n_atoms": n_atoms, "runs": len(runs), "points": sorted(point_label(p) for p in points),
        "seeds_per_point": sorted({len(s) for s in points.values()}),
        # the n deviations of a point sum to zero: n - 1 independent ones (each used with both signs)
        "seed_scatter_independent_deviations": int(sum(len(s) - 1 for s in points.values())),
        "shell_correlation": {**corr, "lags": list(LAGS), "chosen_block_on_fold0": chosen,
                              "mismatch": {b: {f"fold{f}": mismatch(b, f) for f in (0, 1)}
                                           for b in corr["surrogates"]}},
        "surrogate_stated_variance_over_real_run": {
            "per_shell_median": np.nanmedian(padded(stated_ratio), axis=0).tolist() if stated_ratio else [],
            "note": "the surrogate's own d_r_sem**2 over that of the real run it was made from (shells from r = 0)"},
        "surrogates": {b: report(fs) for b, fs in sur_fits.items()},
        "surrogates_chosen_block_out_of_fold": (report([f for f in sur_fits[chosen] if f["fold"] == 1])
                                                if blocks else {}),
        "seed_scatter_single": report(seed_fits),
        "seed_scatter_single_false_anomalous_by_point": false_anomalous_by_point(seed_fits),
        "seed_scatter_single_classical_fits": [f for f in seed_fits if f["kappa_true"] == 0],
        "seed_scatter_joint": report(joint_fits),
        "seed_scatter_joint_fits": joint_fits,
        "seed_scatter_joint_subsets": {str(k): {**report(fs), "points": sorted({f["point"] for f in fs}),
                                                "false_anomalous_by_point": false_anomalous_by_point(fs)}
                                       for k, fs in subset_fits.items()},
        "seed_scatter_joint_subset_fits": {str(k): fs for k, fs in subset_fits.items()},
        "notes": ("seed-scatter single fits use each deviation with both signs (2 fits per seed and truth); "
                  "joint fits draw random signs per seed, so replicas of one point are not independent: "
                  "the effective sample is about the number of points"),
        "seconds": time.time() - t0,
    }
    for name, rep in [(f"surrogates block {b}", out["surrogates"][b]) for b in out["surrogates"]] + [
            *([("surrogates chosen block, fold 1", out["surrogates_chosen_block_out_of_fold"])] if blocks else []),
            ("seed scatter single", out["seed_scatter_single"]), ("seed scatter joint", out["seed_scatter_joint"]),
            *[(f"seed scatter joint, subsets of {k} seeds", out["seed_scatter_joint_subsets"][k])
              for k in out["seed_scatter_joint_subsets"]]]:
        cov = {k: round(v["coverage"]["rate"], 3) for k, v in rep["by_kappa_true"].items() if "coverage" in v}
        fa = rep.get("classical", {}).get("false_anomalous", {})
        print(f"N={n_atoms} {name}: coverage {cov}, false anomalous {fa.get('count')}/{fa.get('n')}", flush=True)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
