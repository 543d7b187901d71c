"""The decision rule on Gaussian nulls drawn from each run's own error model.

For every real run's ``profile.nc`` below ``--runs`` (sizes from the profile's own
attributes, so a folder of re-analysed profiles works as well as a sweep's runs), the
shell means are replaced by a known truth in the model family (the fit's own
shell-averaged basis: classical with the run's fitted amplitude, or screened with
kappa = 0.3, 0.5, 0.8 per lj length and the same d0 at the inflated radius) plus
Gaussian noise drawn from the run's stated shell covariance ``d_r_cov``.  Each null
is fitted as a single run (``kappamap.fit.fit_dataset``).

The noise here is exactly what the error model says it is, so the false-anomalous
rate and the kappa-interval coverage measured here are those of the rule and the
fit alone: the kappa search over the whole screened family (a "look-elsewhere"
effect that would grow with the number of shells, i.e. with N), the BIC penalty
and the error scaling.  Any excess on the real-noise nulls (surrogates, seed
scatter; ``calibrate.py``, ``coverage.py``) over these rates is the real noise
departing from the error model.

Run (writes validation/results/gaussian_nulls.json, all sizes in one file):

    .venv/bin/python validation/gaussian_nulls.py --runs RUNS_DIR [RUNS_DIR ...] [--draws 100]
"""

from __future__ import annotations

import argparse
import collections
import math
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr

from kappamap.fit import fit_dataset
from kappamap.fit.search import shell_basis
from kappamap.models import d0_from_amplitude

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import KAPPAS, binomial  # noqa: E402
from common import command_line, git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent


def null_profiles(ds: xr.Dataset, kappas: tuple[float, ...], draws: int,
                  rng: np.random.Generator) -> tuple[list[tuple[str, float, xr.Dataset]], int]:
    """Gaussian nulls of one profile: ``(truth name, kappa, dataset)`` per draw and truth.

    The truth is evaluated with the fit's own shell model (``shell_basis`` with the
    shells' radial spread), on the shells whose mean, radius and variance are finite;
    the noise is drawn from ``d_r_cov`` on those shells (negative eigenvalues of a
    regularised covariance clipped at 0).  Returns the nulls and the number of shells.
    """
    r = ds["r_mean"].to_numpy() if "r_mean" in ds else ds["r"].to_numpy()
    spread = np.nan_to_num(ds["r_std"].to_numpy()) if "r_std" in ds else np.zeros(len(r))
    cov_all = ds["d_r_cov"].to_numpy()
    ok = np.isfinite(ds["d_r"].to_numpy()) & np.isfinite(r) & np.isfinite(np.diag(cov_all))
    cov = np.nan_to_num(cov_all[np.ix_(ok, ok)])
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    colour = v * np.sqrt(np.clip(w, 0.0, None))
    r_out, r_in = float(ds.attrs["r_out"]), float(ds.attrs["r_in"])
    base = fit_dataset(ds)
    amp_classical = base.amplitude_classical
    d0 = amp_classical * float(shell_basis(np.array([r_in]), None, 0.0, r_out)[0])
    truths = [("classical", 0.0, amp_classical * shell_basis(r[ok], spread[ok], 0.0, r_out))]
    for k in kappas:
        amp = d0 / d0_from_amplitude(1.0, k * k, r_in, r_out)
        truths.append((f"kappa={k:g}", k, amp * shell_basis(r[ok], spread[ok], k * k, r_out)))
    out = []
    for name, k, truth in truths:
        for _ in range(draws):
            d = np.full(len(r), np.nan)
            d[ok] = truth + colour @ rng.standard_normal(int(ok.sum()))
            null = ds.copy()
            null["d_r"] = (ds["d_r"].dims, d)
            out.append((name, k, null))
    return out, int(ok.sum())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", required=True, help="folders searched for profile.nc files")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "gaussian_nulls.json")
    ap.add_argument("--draws", type=int, default=100, help="nulls per run and truth")
    ap.add_argument("--n-atoms", type=int, nargs="*", default=None, help="only runs of these system sizes")
    ap.add_argument("--seed", type=int, default=20261215)
    args = ap.parse_args(argv)
    t0 = time.time()
    rng = np.random.default_rng(args.seed)
    fits: dict = collections.defaultdict(lambda: collections.defaultdict(list))
    shells: dict = collections.defaultdict(list)
    for path in sorted(p for root in args.runs for p in root.rglob("profile.nc")):
        with xr.open_dataset(path) as head:
            n_atoms = int(head.attrs.get("n_atoms", -1))
        if args.n_atoms and n_atoms not in args.n_atoms:
            continue
        ds = xr.load_dataset(path)
        if "d_r_cov" not in ds:
            print(f"{path}: no d_r_cov (re-analyse with validation/reanalyse.py); skipped", flush=True)
            continue
        nulls, n_sh = null_profiles(ds, KAPPAS, args.draws, rng)
        shells[n_atoms].append(n_sh)
        for name, k, null in nulls:
            fr = fit_dataset(null)
            fits[n_atoms][name].append({"response": fr.response, "delta_bic": fr.delta_bic,
                                        "kappa_lo": fr.kappa_lo, "kappa_hi": fr.kappa_hi, "kappa_true": k})
    sizes = {}
    for n_atoms in sorted(fits):
        row: dict = {"runs": len(shells[n_atoms]), "shells_median": float(np.median(shells[n_atoms]))}
        for name, fs in fits[n_atoms].items():
            resp = collections.Counter(f["response"] for f in fs)
            dbic = np.array([f["delta_bic"] for f in fs])
            e = {"n": len(fs), "responses": dict(resp),
                 "anomalous": binomial(resp["anomalous"], len(fs)),
                 "delta_bic_q95": float(np.nanpercentile(dbic, 95)),
                 "delta_bic_q99": float(np.nanpercentile(dbic, 99))}
            if name != "classical":
                cov = [f["kappa_lo"] <= f["kappa_true"] <= f["kappa_hi"] for f in fs
                       if math.isfinite(f["kappa_lo"]) and math.isfinite(f["kappa_hi"])]
                e["coverage"] = binomial(int(np.sum(cov)), len(cov))
            row[name] = e
        sizes[str(n_atoms)] = row
        c = row["classical"]
        print(f"N={n_atoms}: {row['runs']} runs, {row['shells_median']:g} shells; classical: anomalous "
              f"{c['anomalous']['rate']:.4f} +- {c['anomalous']['err']:.4f}, delta_bic q99 {c['delta_bic_q99']:.2f}; "
              + "; ".join(f"{k}: power {row[k]['anomalous']['rate']:.2f} coverage {row[k]['coverage']['rate']:.3f}"
                          for k in row if k.startswith("kappa=")), flush=True)
    write_results(args.out, {
        "command": command_line(__file__, argv), "commit": git_commit(),
        "draws_per_run_and_truth": args.draws, "seed": args.seed,
        "noise": "Gaussian, from each run's d_r_cov; truth in the fit's shell-averaged model family",
        "sizes": sizes, "seconds": time.time() - t0})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
