"""Benchmark of the analysis stage on a synthetic N = 42876 inflation run.

A jittered cubic point set (spacing chosen so 42875 points fill a sphere of
radius ~24.5, plus the centre sphere at the origin) gets a known screened
radial displacement field (kappa = 0.5, d0 = 0.04 at r_in = 0.65) plus
Gaussian per-particle noise; the two dumps are written with every column the
workflow writes, at %.17g, into a temporary directory.  Timed on one core
(BLAS/OpenMP threads set to 1): reading both dumps, the profile, the two
fits (one ``fit_dataset`` call fits both models), the totals, and the non-affine
displacement D2min of every sphere (cutoff 2.0 lj length).

Fit with a full shell covariance: the same profile with a synthetic covariance
``d_r_cov`` (neighbouring shells correlated by 0.3, ``C_ij = s_i s_j 0.3^|i-j|``)
fitted by generalised least squares (target: profile + both fits <= 2 s); a
joint fit of 8 seeds (the profile plus 8 independent draws of correlated noise,
each seed with its own covariance; target <= 5 s); and the aggregation of 10^4
result records carrying that covariance into the phase map and the joint-fit
summary, with the record generator of ``bench_workflow.py`` (target < 10 s,
< 1 GiB).

Run:  .venv/bin/python bench/bench_analysis.py [--skip-aggregation]   (writes bench/results/analysis.json)
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from kappamap.dump import read_dump, write_dump  # noqa: E402
from kappamap.analysis import PROFILE_VARIABLES  # noqa: E402
from kappamap.cli import json_safe  # noqa: E402
from kappamap.fit import fit_dataset, fit_joint, profile_input  # noqa: E402
from kappamap.models import d0_from_amplitude, screened_model  # noqa: E402
from kappamap.plasticity import non_affine  # noqa: E402
from kappamap.profile import profile_dataset  # noqa: E402
from kappamap.shellnoise import ERROR_MODEL  # noqa: E402

N = 42876
R_OUT = 25.0
R_IN = 0.65
KAPPA2 = 0.25
D0 = 0.04
NOISE = 1e-3  # per displacement component [lj length]
REPEATS = 5

COLUMNS = ["type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz",
           "f_wall[1]", "f_wall[2]", "f_wall[3]", "f_wall[4]"]


def make_dumps(directory: Path, seed: int = 0) -> tuple[Path, Path]:
    rng = np.random.default_rng(seed)
    a = (4.0 / 3.0 * np.pi * 24.5**3 / (N - 1)) ** (1 / 3)
    m = int(np.ceil(25.0 / a)) + 1
    g = (np.arange(-m, m) + 0.5) * a
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts = pts[np.argsort(np.einsum("ij,ij->i", pts, pts))[: N - 1]]
    pts += rng.uniform(-0.15 * a, 0.15 * a, pts.shape)
    pos = np.vstack([[0.0, 0.0, 0.0], pts])
    r = np.linalg.norm(pos, axis=1)
    r[0] = 1.0
    amp = D0 / d0_from_amplitude(1.0, KAPPA2, R_IN, R_OUT)
    disp = pos / r[:, None] * screened_model(r, amp, KAPPA2, R_OUT)[:, None]
    disp += NOISE * rng.standard_normal(disp.shape)
    disp[0] = 0.0
    radius = np.where(rng.random(N) < 0.5, 0.5, 0.7)
    radius[0] = 0.5
    rad_after = radius.copy()
    rad_after[0] = R_IN
    ids = pd.Index(np.arange(1, N + 1), name="id")
    box = np.array([[-25.5, 25.5]] * 3)

    def frame(p: np.ndarray, rad: np.ndarray) -> pd.DataFrame:
        df = pd.DataFrame(0.0, index=ids, columns=COLUMNS)
        df["type"] = np.where(rad > 0.6, 2, 1)
        df["radius"], df["mass"] = rad, 1.0
        df["x"], df["y"], df["z"] = p[:, 0], p[:, 1], p[:, 2]
        df[["vx", "vy", "vz", "fx", "fy", "fz"]] = 1e-9 * rng.standard_normal((N, 6))
        return df

    before, after = directory / "before.dump", directory / "after.dump"
    write_dump(before, frame(pos, radius).sample(frac=1.0, random_state=1), box, 0)
    write_dump(after, frame(pos + disp, rad_after).sample(frac=1.0, random_state=2), box, 1000)
    return before, after


def best_of(fn, repeats: int = REPEATS):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


COV_RHO = 0.3
JOINT_SEEDS = 8


def with_covariance(ds, rho: float = COV_RHO):
    """The profile with a synthetic shell covariance d_r_cov [lj length^2] (NaN where d_r_sem is)."""
    sem = ds["d_r_sem"].to_numpy()
    idx = np.arange(len(sem))
    cov = np.outer(sem, sem) * rho ** np.abs(idx[:, None] - idx[None, :])
    return ds.assign(d_r_cov=(("r", "r_"), cov)).assign_coords(r_=ds["r"].to_numpy())


def joint_inputs(ds, n_seeds: int, seed: int = 3) -> list:
    """n_seeds profiles: the profile's d_r plus independent draws of its correlated noise."""
    rng = np.random.default_rng(seed)
    base, _ = profile_input(ds)
    ok = np.isfinite(np.diag(ds["d_r_cov"].to_numpy()))
    chol = np.linalg.cholesky(ds["d_r_cov"].to_numpy()[np.ix_(ok, ok)])
    out = []
    for _ in range(n_seeds):
        p, _ = profile_input(ds)
        d = np.array(base.d_r, dtype=float)
        d[ok] += chol @ rng.standard_normal(int(ok.sum()))
        p.d_r = d
        out.append(p)
    return out


def template_record(ds, fit) -> dict:
    """A result record of the synthetic run, with the profile block the analysis writes (covariance included)."""
    profile = {name: np.asarray(ds[name].values, dtype=float).tolist() for name in PROFILE_VARIABLES if name in ds}
    profile.update(r_out=R_OUT, r_in=R_IN, shell_width=1.0)
    return json_safe({
        "parameters": {"n_atoms": N, "k_n": 2000.0, "phi": 0.647, "drag_ratio": 0.0035, "seed": 1},
        "inflation": {"inflation_percent": 10.0, "r_in": R_IN, "contacts_changed": 100.0, "steps": 1000},
        "pack": {"pressure_wall": 1.0, "contact_number": 6.0}, "derived": {"r_out": R_OUT},
        "converged": True, "healthy": True, "lammps_version": "bench", "fit": fit.to_dict(), "profile": profile,
    })


def aggregation(template: dict) -> dict:
    """10^4 records (bench_workflow's generator) with covariances -> phase map and joint-fit summary."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_workflow import aggregation_benchmark

    with tempfile.TemporaryDirectory() as tmp:
        figures = aggregation_benchmark(Path(tmp), template)
    record_kib = len(json.dumps(template)) / 1024
    return {k.replace("aggregate_", "aggregate_cov_"): v for k, v in figures.items()
            if k not in ("aggregate_target_s", "aggregate_target_mib")} | {
        "aggregate_cov_record_kib": record_kib, "aggregate_cov_target_s": 10, "aggregate_cov_target_mib": 1024}


def main(skip_aggregation: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        before, after = make_dumps(Path(tmp))
        size_mb = (before.stat().st_size + after.stat().st_size) / 1e6
        t_read, (db, da) = best_of(lambda: (read_dump(before), read_dump(after)))
    t_profile, ds = best_of(lambda: profile_dataset(db, da, r_out=R_OUT))
    t_fit, res = best_of(lambda: fit_dataset(ds))
    t_d2min, nonaffine = best_of(lambda: non_affine(db.positions, da.positions, 2.0))
    ds_cov = with_covariance(ds)
    t_fit_cov, res_cov = best_of(lambda: fit_dataset(ds_cov))
    seeds = joint_inputs(ds_cov, JOINT_SEEDS)
    t_joint, joint = best_of(lambda: fit_joint(seeds, R_OUT, R_IN))
    load = os.getloadavg()
    results = {
        "n_atoms": N,
        "dump_megabytes_both": round(size_mb, 1),
        "read_both_dumps_s": t_read,
        "profile_s": t_profile,
        "profile_includes_error_model": ERROR_MODEL,
        "total_profile_covariance_and_both_fits_own_covariance_s": t_profile + t_fit,
        "fits_classical_and_screened_s": t_fit,
        "total_profile_plus_fits_s": t_profile + t_fit,
        "total_including_read_s": t_read + t_profile + t_fit,
        "target_profile_plus_fits_s": 2.0,
        "fits_full_covariance_s": t_fit_cov,
        "total_profile_plus_fits_full_covariance_s": t_profile + t_fit_cov,
        "kappa_fit_full_covariance": res_cov.kappa,
        "kappa_interval_full_covariance": [res_cov.kappa_lo, res_cov.kappa_hi],
        "covariance_rho_neighbours": COV_RHO,
        "joint_fit_seeds": JOINT_SEEDS,
        "joint_fit_s": t_joint,
        "joint_fit_target_s": 5.0,
        "joint_fit_kappa": joint.kappa,
        "joint_fit_kappa_interval": [joint.kappa_lo, joint.kappa_hi],
        "load_average_1_5_15": list(load),
        "d2min_s": t_d2min,
        "d2min_median_neighbours": float(np.median(nonaffine.n_neighbours)),
        "timing": f"best of {REPEATS}, one core (OMP/BLAS threads = 1)",
        "kappa_true": KAPPA2**0.5,
        "kappa_fit": res.kappa,
        "kappa_err": res.kappa_err,
        "d0_true": D0,
        "d0_fit": res.d0,
        "d0_err": res.d0_err,
        "response": res.response,
        "delta_bic": res.delta_bic,
        "chi2_red_screened": res.chi2_red_screened,
        "n_shells": res.n_shells,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
    }
    if not skip_aggregation:
        results |= aggregation(template_record(ds_cov, res_cov))
        results["load_average_after_aggregation"] = list(os.getloadavg())
    out_dir = Path(__file__).resolve().parent / "results"
    out_dir.mkdir(exist_ok=True)
    (out_dir / "analysis.json").write_text(json.dumps(results, indent=2) + "\n")
    for k, v in results.items():
        print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-aggregation", action="store_true", help="leave out the 10^4-record aggregation")
    main(parser.parse_args().skip_aggregation)
