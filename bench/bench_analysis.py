"""Benchmark of the analysis stage on a synthetic N = 42876 inflation run.

A jittered cubic point set (spacing chosen so 42875 points fill a sphere of
radius ~24.5, plus the centre sphere at the origin) gets a known screened
radial displacement field (kappa = 0.5, d0 = 0.04 at r_in = 0.65) plus
Gaussian per-particle noise; the two dumps are written with every column the
workflow writes, at %.17g, into a temporary directory.  Timed on one core
(BLAS/OpenMP threads set to 1): reading both dumps, the profile, the two
fits (one ``fit_dataset`` call fits both models), the totals, and the non-affine
displacement D2min of every sphere (cutoff 2.0 lj length).

Run:  .venv/bin/python bench/bench_analysis.py   (writes bench/results/analysis.json)
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from kappamap.dump import read_dump, write_dump  # noqa: E402
from kappamap.fit import fit_dataset  # noqa: E402
from kappamap.models import d0_from_amplitude, screened_model  # noqa: E402
from kappamap.plasticity import non_affine  # noqa: E402
from kappamap.profile import profile_dataset  # noqa: E402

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


def main() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        before, after = make_dumps(Path(tmp))
        size_mb = (before.stat().st_size + after.stat().st_size) / 1e6
        t_read, (db, da) = best_of(lambda: (read_dump(before), read_dump(after)))
    t_profile, ds = best_of(lambda: profile_dataset(db, da, r_out=R_OUT))
    t_fit, res = best_of(lambda: fit_dataset(ds))
    t_d2min, nonaffine = best_of(lambda: non_affine(db.positions, da.positions, 2.0))
    results = {
        "n_atoms": N,
        "dump_megabytes_both": round(size_mb, 1),
        "read_both_dumps_s": t_read,
        "profile_s": t_profile,
        "fits_classical_and_screened_s": t_fit,
        "total_profile_plus_fits_s": t_profile + t_fit,
        "total_including_read_s": t_read + t_profile + t_fit,
        "target_profile_plus_fits_s": 2.0,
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
    out_dir = Path(__file__).resolve().parent / "results"
    out_dir.mkdir(exist_ok=True)
    (out_dir / "analysis.json").write_text(json.dumps(results, indent=2) + "\n")
    for k, v in results.items():
        print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")
    return results


if __name__ == "__main__":
    main()
