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

The surrogates' cleaning degree (``--l-remove``; ``auto``: the degree among 2, 3, 4
whose surrogates' shell-mean variance matches the seed scatter best at each size,
:func:`prepare_size`; ``match``: the mixture of two neighbouring degrees' cleanings
whose variance matches it exactly, computed without random draws,
:func:`choose_matched_cleaning`) is chosen before any fit and recorded in the results file.

Runs are found anywhere under RUNS_DIR (a ``run.json`` record beside its final
dump) and grouped by their records' coordinates, never by path names; every
system size N gets its own results file.  Run (writes
validation/results/calibration_n<N>.json):

    .venv/bin/python validation/calibrate.py --runs RUNS_DIR [--per-run 3] [--l-remove auto] [--radial-block 3|none]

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
from scipy.spatial.transform import Rotation

from kappamap.dump import read_dump
from kappamap.fit import fit_dataset
from kappamap.models import classical_basis
from kappamap.profile import DEFAULT_WALL_EXCLUSION, profile_from_radial, radial_displacement
from kappamap.shellnoise import DEFAULT_CORRECTION, ERROR_MODEL, SPECTRAL_CORRECTION, variance_factor
from kappamap.surrogates import (DEFAULT_RADIAL_BLOCK, SECTOR_DIRECTIONS, classical_truth, clean_residual,
                                 screened_truth, sector_index, shell_mean_radius, surrogate)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, find_runs, git_commit, point_label, point_of, write_results  # noqa: E402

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




#: cleaning degrees tried by ``--l-remove auto`` (see :func:`prepare_size`)
L_REMOVE_CANDIDATES = (2, 3, 4)


#: cleaning degrees mixed by ``--l-remove match`` (see :func:`choose_matched_cleaning`); it may
#: also clean less than ``auto`` does (translations only, l = 1), where l <= 2 is already too quiet
MATCH_CANDIDATES = (1, 2, 3, 4)

#: ``--l-remove match``: the rotations of the sector cones over which the surrogates' expected
#: shell-mean variance is averaged, drawn once from a fixed seed, so that every script that
#: cleans the same runs makes the same choice (see :func:`choose_matched_cleaning`)
MATCH_ROTATIONS = 256
MATCH_ROTATION_SEED = 20261216

L_REMOVE_HELP = ("highest spherical-harmonic degree removed from the residual per shell before the flips: "
                 "a degree, a comma list, 'auto' (%s, the default: of several, the one whose surrogates match the "
                 "seed scatter best at each size, from random check surrogates) or 'match' (the mixture of two "
                 "neighbouring degrees of %s whose surrogates match the seed scatter exactly, computed without random "
                 "draws)" % (",".join(map(str, L_REMOVE_CANDIDATES)), ",".join(map(str, MATCH_CANDIDATES))))


def parse_l_remove(text: str) -> tuple[int, ...]:
    """``"auto"`` -> :data:`L_REMOVE_CANDIDATES`; ``"match"`` -> :data:`MATCH_CANDIDATES`; ``"3"`` -> (3,);
    ``"2,3"`` -> (2, 3)."""
    if str(text).strip().lower() == "auto":
        return L_REMOVE_CANDIDATES
    if is_match(text):
        return MATCH_CANDIDATES
    values = tuple(int(t) for t in str(text).split(",") if t.strip())
    if not values or min(values) < 1:
        raise ValueError(f"--l-remove must be 'auto', 'match' or positive degrees, got {text!r}")
    return values


def is_match(text: str) -> bool:
    """Whether ``--l-remove`` asks for the matched mixture (:func:`choose_matched_cleaning`)."""
    return str(text).strip().lower() == "match"


def variance_check(runs: list[dict], key: str) -> dict:
    """Shell-mean variance of the surrogates and of the seeds, both over the error model's variance.

    ``runs`` are the prepared runs of one size (:func:`prepare_size`); ``key`` names the
    surrogates' shell-mean variances in them.  Seed: ``sum_p S_pk / v_pk / sum_p (n_p - 1)``
    pooled over the points; surrogate: the mean over runs of ``var_sur / v``.
    """
    by_point = collections.defaultdict(list)
    for run in runs:
        by_point[run["point"]].append(run)
    n_sh = min(len(run["seed_means"]) for run in runs)
    seed_num, seed_dof, sur = np.zeros(n_sh), np.zeros(n_sh), []
    for seeds in by_point.values():
        if len(seeds) < 2:
            continue
        sm = np.array([run["seed_means"][:n_sh] for run in seeds])
        vbar = np.nanmean(np.array([run["model_var"][:n_sh] for run in seeds]), axis=0)
        ok = np.isfinite(vbar) & np.all(np.isfinite(sm), axis=0)
        seed_num[ok] += (np.sum((sm - sm.mean(0)) ** 2, axis=0) / vbar)[ok]
        seed_dof[ok] += len(sm) - 1
        sur.append(np.where(ok, np.array([run[key][:n_sh] for run in seeds]).mean(0) / vbar, np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        seed_rel = np.where(seed_dof > 0, seed_num / seed_dof, np.nan)
        sur_rel = np.nanmean(sur, axis=0) if sur else np.full(n_sh, np.nan)
    return {"seed_variance_over_model": seed_rel.tolist(), "surrogate_variance_over_model": sur_rel.tolist(),
            "surrogate_over_seed": (sur_rel / seed_rel).tolist(), "seed_dof": seed_dof.tolist()}


def match_score(over_seed: list[float]) -> float:
    """Median of surrogate / seed shell-mean variance over the shells from 1 lj length out.

    Shell 0-1 lj length (the inflated sphere's first neighbours, never fitted) is left out.
    """
    v = np.asarray(over_seed[1:], dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(np.median(v)) if len(v) else math.nan


def choose_l_remove(scores: dict[int, float]) -> int:
    """The cleaning degree whose surrogate / seed variance ratio is closest to 1 on a log scale.

    ``scores`` maps each candidate degree to its :func:`match_score`; a single candidate,
    or none with a finite score, gives the first candidate.
    """
    finite = [l for l, v in scores.items() if math.isfinite(v) and v > 0]
    if len(scores) == 1 or not finite:
        return next(iter(scores))
    return min(finite, key=lambda l: abs(math.log(scores[l])))


def flip_variance_terms(rd, residuals: list[np.ndarray], edges: np.ndarray, keep: np.ndarray,
                        rotations: np.ndarray) -> np.ndarray:
    """Shell-mean variance of plain sign-flip surrogates, exact over the signs, for mixtures of residuals.

    For one rotation of the 12 cones, a surrogate's shell-mean deviation is
    ``sum_j s_j R_kj / n_k``: independent signs ``s_j`` per sector, ``R_kj`` the residual summed
    over the kept particles of shell k in sector j, ``n_k`` the kept particles of shell k (as
    :func:`shell_means` counts them).  Its variance over the signs is ``sum_j R_kj**2 / n_k**2``,
    and the mean over the signs is 0, so its variance over rotations and signs is that sum's
    mean over the rotations.  Radial blocks of flips (``surrogate(radial_block=...)``) do not
    change it: a shell lies in one block.

    Parameters
    ----------
    rd : RadialDisplacement
        The real run.
    residuals : list of ndarray, each shape (n,)
        Cleaned residuals [lj length] (NaN counts as 0, as in :func:`kappamap.surrogates.surrogate`).
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length].
    keep : ndarray of bool, shape (n,)
        The particles the shell means use.
    rotations : ndarray, shape (n_rot, 3, 3)
        Rotations of the cones to average over.

    Returns
    -------
    ndarray, shape (n_res, n_res, n_shells)
        ``G[a, b, k]``, the mean over rotations of ``sum_j R^a_kj R^b_kj / n_k**2`` [lj length**2]:
        the residual ``sum_a w_a residuals[a]`` gives surrogates with shell-mean variance
        ``sum_ab w_a w_b G[a, b, k]``.  NaN for empty shells.
    """
    n_shells, n_sec = len(edges) - 1, len(SECTOR_DIRECTIONS)
    idx = np.searchsorted(edges, rd.r[keep], side="right") - 1
    inside = (idx >= 0) & (idx < n_shells)
    idx = idx[inside]
    unit = (rd.rel_before[keep] / rd.r[keep, None])[inside]
    values = np.array([np.nan_to_num(np.asarray(res, dtype=float)[keep][inside]) for res in residuals])
    cnt = np.bincount(idx, minlength=n_shells).astype(float)
    gram = np.zeros((len(residuals), len(residuals), n_shells))
    for rotation in rotations:
        cell = idx * n_sec + sector_index(unit, rotation)
        sums = np.array([np.bincount(cell, weights=v, minlength=n_shells * n_sec) for v in values])
        sums = sums.reshape(len(residuals), n_shells, n_sec)
        gram += np.einsum("akj,bkj->abk", sums, sums)
    with np.errstate(invalid="ignore", divide="ignore"):
        return gram / len(rotations) / cnt**2


def _mixture_variance(gram: np.ndarray, a: int, b: int, t: float) -> np.ndarray:
    """Shell-mean variance of ``(1 - t) residual_a + t residual_b`` from :func:`flip_variance_terms`."""
    return (1 - t) ** 2 * gram[a, a] + 2 * t * (1 - t) * gram[a, b] + t**2 * gram[b, b]


def choose_matched_cleaning(runs: list[dict], candidates: tuple[int, ...], scaled_check: bool = True,
                            tol: float = 1e-4) -> dict:
    """The surrogates' cleaning that matches the seed scatter: a mixture of two neighbouring degrees.

    Every run's residual is cleaned of its ``1 <= l <= L`` patterns for each candidate ``L``
    (ascending), and the plain-flip surrogates' shell-mean variance of each cleaning, and of
    every mixture ``(1 - t) res_L + t res_L'`` of two neighbouring ones, is computed exactly over
    the signs and averaged over :data:`MATCH_ROTATIONS` fixed rotations
    (:func:`flip_variance_terms`), with no random draws: the choice is a property of the runs.
    The score is the median surrogate / seed variance over the shells (:func:`match_score`,
    pooled over points as :func:`variance_check`).  Where two neighbouring degrees bracket 1,
    ``t`` is set by bisection so that the score is 1 (to ``tol``); otherwise the candidate whose
    score is closest to 1 on a log scale is used (:func:`choose_l_remove`).  Cleaning more
    removes more of each shell's low-l power, so the score falls from one degree to the next.

    ``runs`` as for :func:`choose_cleaning`; each gets ``amp``, ``residual`` (the mixture) and the
    exact ``sur_var_plain`` (and ``sur_var``, the plain one times the spectral correction's
    factor ``g(r_mean / r_out)`` of each shell, with ``scaled_check``).  Returns the choice:
    ``l_remove`` = ``L + t`` (the mixture's degree, dimensionless), the pair, ``t``, the
    candidates' scores and the matched score.
    """
    candidates = tuple(sorted(candidates))
    rotations = Rotation.random(MATCH_ROTATIONS, np.random.default_rng(MATCH_ROTATION_SEED)).as_matrix()
    n_c = len(candidates)
    for run in runs:
        residuals = []
        for l_remove in candidates:
            residual, run["amp"] = clean_residual(run["rd"], run["r_out"], run["edges"], l_remove=l_remove,
                                                  r_min=run["rd"].r_in)
            residuals.append(residual)
        run["_residuals"] = residuals
        run["_gram"] = flip_variance_terms(run["rd"], residuals, run["edges"], run["keep"], rotations)

    def check(a: int, t: float) -> dict:
        b = min(a + 1, n_c - 1)
        for run in runs:
            run["_sur_var"] = _mixture_variance(run["_gram"], a, b, t)
        return variance_check(runs, "_sur_var")

    checks = {candidates[i]: check(i, 0.0) for i in range(n_c)}
    scores = {l: match_score(c["surrogate_over_seed"]) for l, c in checks.items()}
    bracket = next((i for i in range(n_c - 1)
                    if math.isfinite(scores[candidates[i]]) and math.isfinite(scores[candidates[i + 1]])
                    and scores[candidates[i]] >= 1.0 >= scores[candidates[i + 1]]), None)
    if bracket is None:
        a, t = candidates.index(choose_l_remove(scores)), 0.0
    else:
        a, lo, hi = bracket, 0.0, 1.0
        while hi - lo > tol:  # the score is continuous in t, >= 1 at lo and <= 1 at hi
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if match_score(check(a, mid)["surrogate_over_seed"]) >= 1.0 else (lo, mid)
        t = 0.5 * (lo + hi)
    b = min(a + 1, n_c - 1)
    matched = check(a, t)
    for run in runs:
        run["residual"] = (1 - t) * np.nan_to_num(run["_residuals"][a]) + t * np.nan_to_num(run["_residuals"][b])
        run["residual"][~np.isfinite(run["_residuals"][a])] = np.nan
        run["sur_var_plain"] = run.pop("_sur_var")
        if scaled_check:
            r_mean = shell_mean_radius(run["rd"].r, run["edges"])  # as surrogate() scales them
            run["sur_var"] = run["sur_var_plain"] * variance_factor(r_mean / run["r_out"], SPECTRAL_CORRECTION)
        else:
            run["sur_var"] = None
        del run["_residuals"], run["_gram"]
    return {"l_remove": round(candidates[a] + t, 4), "mode": "match", "candidates": list(candidates),
            "pair": [candidates[a], candidates[b]], "fraction_of_next_degree": t,
            "median_surrogate_over_seed": {str(l): scores[l] for l in candidates},
            "matched_median_surrogate_over_seed": match_score(matched["surrogate_over_seed"]),
            "surrogate_over_seed_by_l_remove": {str(l): checks[l]["surrogate_over_seed"] for l in candidates},
            "surrogate_over_seed_matched": matched["surrogate_over_seed"],
            "rotations": MATCH_ROTATIONS, "rotation_seed": MATCH_ROTATION_SEED,
            "rule": "residual (1 - t) res_L + t res_L' of the neighbouring degrees L < L' whose median surrogate / "
                    "seed shell-mean variance (shells from 1 lj length out, exact over the signs, mean over fixed "
                    "rotations) brackets 1, with t such that it is 1; else the candidate closest to 1 on a log scale"}


def choose_cleaning(runs: list[dict], candidates: tuple[int, ...], n_check: int, seed: int, block,
                    scaled_check: bool = True, match: bool = False) -> dict:
    """Choose the surrogates' cleaning degree of one size from its seeds (in place on ``runs``).

    Each run's residual is cleaned of its ``1 <= l <= l_remove`` patterns for every
    candidate degree, and ``n_check`` plain-flip surrogates per run (classical truth, no
    fit) give the surrogates' shell-mean variance, compared with the seed-to-seed variance
    of the same points (:func:`variance_check`).  The degree whose median ratio over the
    shells (:func:`match_score`) is closest to 1 on a log scale is chosen
    (:func:`choose_l_remove`): the surrogates then carry the real runs' noise at the
    seeds' level, with the shape of each run's own residual.  One candidate is used as given.

    ``runs`` are dicts with ``rd``, ``r_out``, ``edges``, ``keep``, ``point``, ``n_atoms``,
    ``seed_means`` and ``model_var``; each gets ``amp``, ``residual`` of the chosen degree
    and the check's variances ``sur_var_plain`` (and ``sur_var``, the scaled variant, with
    ``scaled_check``).  Returns the choice (``l_remove``, the candidates' scores and checks).
    With ``match`` the choice is :func:`choose_matched_cleaning` (no random draws; ``n_check``,
    ``seed`` and ``block`` are not used).
    """
    if match:
        return choose_matched_cleaning(runs, candidates, scaled_check)
    n_atoms = int(runs[0]["n_atoms"])
    checks, residuals = {}, {}
    for l_remove in candidates:
        rng = np.random.default_rng([seed, n_atoms, l_remove])  # the same draws whatever the other candidates
        for i, run in enumerate(runs):
            residual, amp = clean_residual(run["rd"], run["r_out"], run["edges"], l_remove=l_remove, r_min=run["rd"].r_in)
            residuals[l_remove, i], run["amp"] = residual, amp
            truth0 = classical_truth(amp, run["r_out"])
            factors = (("sur_var_plain", None), ("sur_var", SPECTRAL_CORRECTION)) if scaled_check else (("sur_var_plain", None),)
            for key, factor in factors:
                m = np.array([shell_means(surrogate(run["rd"], residual, truth0, run["edges"], run["r_out"], rng,
                                                    shell_mean_factor=factor, radial_block=block), run["edges"], run["keep"])
                              for _ in range(n_check)])
                run[f"{key}_{l_remove}"] = np.var(m, axis=0, ddof=1)
        checks[l_remove] = variance_check(runs, f"sur_var_plain_{l_remove}")
    scores = {l: match_score(c["surrogate_over_seed"]) for l, c in checks.items()}
    chosen = choose_l_remove(scores)
    for i, run in enumerate(runs):
        run["residual"] = residuals[chosen, i]
        run["sur_var_plain"] = run[f"sur_var_plain_{chosen}"]
        run["sur_var"] = run.get(f"sur_var_{chosen}")
    return {"l_remove": chosen, "candidates": list(candidates),
            "median_surrogate_over_seed": {str(l): scores[l] for l in candidates},
            "surrogate_over_seed_by_l_remove": {str(l): checks[l]["surrogate_over_seed"] for l in candidates},
            "rule": "the candidate whose median surrogate / seed shell-mean variance (shells from 1 lj length "
                    "out) is closest to 1 on a log scale"}


def prepare_size(run_dirs: list[Path], candidates: tuple[int, ...], n_check: int, seed: int,
                 block, wx: float, scaled_check: bool = True, match: bool = False) -> tuple[list[dict], dict]:
    """Load the runs of one size and choose the surrogates' cleaning degree (:func:`choose_cleaning`).

    Returns the prepared runs (dicts with ``dir``, ``record``, ``rd``, ``r_out``, ``edges``,
    ``keep``, ``point``, ``amp``, ``residual`` of the chosen degree, ``seed_means``,
    ``model_var`` and the check's variances) and the choice.
    """
    runs = []
    for run_dir in run_dirs:
        record, rd = load_run(run_dir)
        r_out = float(record["derived"]["r_out"])
        edges = np.arange(math.ceil(r_out) + 1, dtype=float)
        keep = rd.r <= r_out - wx
        # the error model's variance of this run: both scatters are measured in its units
        real = profile_from_radial(rd, r_out, slab_half_width=None, wall_exclusion=wx)
        runs.append({"dir": run_dir, "record": record, "rd": rd, "r_out": r_out, "edges": edges, "keep": keep,
                     "point": point_of(record), "n_atoms": int(record["parameters"]["n_atoms"]),
                     "seed_means": shell_means(rd, edges, keep), "model_var": np.diag(real["d_r_cov"].to_numpy())})
    return runs, choose_cleaning(runs, candidates, n_check, seed, block, scaled_check, match)


def runs_by_size(run_dirs: list[Path], sizes: list[int] | None) -> dict[int, list[Path]]:
    """Run directories grouped by their records' ``n_atoms`` (only ``sizes`` when given)."""
    out: dict[int, list[Path]] = collections.defaultdict(list)
    for run_dir in run_dirs:
        n_atoms = int(json.loads((run_dir / "run.json").read_text())["parameters"]["n_atoms"])
        if not sizes or n_atoms in sizes:
            out[n_atoms].append(run_dir)
    return dict(sorted(out.items()))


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
    ap.add_argument("--l-remove", default="auto", help=L_REMOVE_HELP)
    ap.add_argument("--radii", choices=("physical", "floating"), default="physical",
                    help="fit mode of the radii (kappamap.fit.floating)")
    args = ap.parse_args(argv)
    args.command = command_line(__file__, argv)  # recorded in the results file
    candidates = parse_l_remove(args.l_remove)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    block = None if args.radial_block.strip().lower() == "none" else int(args.radial_block)
    run_dirs = find_runs(args.runs)
    if args.max_runs:
        run_dirs = run_dirs[:: max(1, len(run_dirs) // args.max_runs)][: args.max_runs]
    wx = DEFAULT_WALL_EXCLUSION
    for n_atoms, dirs in runs_by_size(run_dirs, args.n_atoms).items():
        runs, choice = prepare_size(dirs, candidates, args.check_per_run, args.seed, block, wx,
                                    match=is_match(args.l_remove))
        print(f"N={n_atoms}: {len(runs)} runs loaded; median surrogate / seed variance by l_remove "
              f"{ {l: round(v, 2) for l, v in choice['median_surrogate_over_seed'].items()} }: "
              f"l_remove = {choice['l_remove']} ({time.time() - t0:.0f} s)", flush=True)
        fits = []
        for n_run, run in enumerate(runs):
            rd, r_out, residual, amp = run["rd"], run["r_out"], run["residual"], run["amp"]
            d0 = amp * float(classical_basis(rd.r_in, r_out))
            truths = [("classical", 0.0, classical_truth(amp, r_out))] + [
                (f"kappa={k:g}", k, screened_truth(k, d0, rd.r_in, r_out)) for k in KAPPAS]
            for name, kappa, truth in truths:
                for _ in range(args.per_run):
                    sur = surrogate(rd, residual, truth, run["edges"], r_out, rng, radial_block=block)
                    ds = profile_from_radial(sur, r_out, slab_half_width=None, wall_exclusion=wx)
                    fr = fit_dataset(ds, radii=args.radii)
                    fits.append({"point": point_label(run["point"]), "run": str(run["dir"].relative_to(args.runs)),
                                 "truth": name, "kappa_true": kappa, "response": fr.response,
                                 "delta_bic": fr.delta_bic, "kappa": fr.kappa, "kappa2": fr.kappa2,
                                 "kappa_lo": fr.kappa_lo, "kappa_hi": fr.kappa_hi,
                                 "kappa_at_bound": bool(fr.kappa_at_bound), "snr": fr.snr,
                                 "chi2_red_classical": fr.chi2_red_classical, "p_classical": fr.p_classical})
            if n_run % 10 == 0:
                print(f"N={n_atoms}: {n_run + 1}/{len(runs)} runs fitted, {time.time() - t0:.0f} s", flush=True)
        summarise(args, n_atoms, fits, runs, choice, block, wx, t0)
    return 0


def summarise(args, n_atoms: int, fits: list[dict], runs: list[dict], choice: dict, block, wx: float,
              t0: float) -> None:
    """Rates, threshold scan and the surrogate check of one system size; writes its results file."""
    # 1. surrogate shell-mean variance vs seed variance, both over the error model's variance
    plain, scaled = variance_check(runs, "sur_var_plain"), variance_check(runs, "sur_var")
    surrogate_check = {
        "seed_variance_over_model": plain["seed_variance_over_model"],
        "surrogate_variance_over_model": scaled["surrogate_variance_over_model"],
        "surrogate_plain_flips_variance_over_model": plain["surrogate_variance_over_model"],
        "seed_dof": plain["seed_dof"],
        "surrogate_over_seed": scaled["surrogate_over_seed"],
        "surrogate_plain_flips_over_seed": plain["surrogate_over_seed"],
    }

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
        "command": args.command,
        "commit": git_commit(),
        "error_model": ERROR_MODEL,
        "variance_correction": DEFAULT_CORRECTION,
        "surrogate_shell_mean_scaling": "none (plain sign flips); the scaled variant is only checked",
        "surrogate_radial_block": "none (one sign per sector for all shells)" if block is None else block,
        "wall_exclusion": wx,
        "n_atoms": n_atoms,
        "radii": args.radii,
        "runs": len(runs),
        "points": sorted({point_label(run["point"]) for run in runs}),
        "seeds_per_point": sorted(collections.Counter(run["point"] for run in runs).values()),
        "surrogates_per_run_and_truth": args.per_run,
        "sectors": "12 icosahedral cones, randomly rotated per surrogate",
        "l_remove": choice["l_remove"],
        "l_remove_choice": choice,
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
