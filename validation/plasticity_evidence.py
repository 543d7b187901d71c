"""Is the evidence against classical elasticity larger in the runs that rearranged more?

arXiv 2209.05311 ties the anomalous response to plastic rearrangements caused by
the inflation.  Every run records the fraction of contacts broken or made during
its re-relaxation (``contacts_changed_fraction`` in ``phase_map.nc``).  This
script asks whether that fraction goes with the run's evidence for a
non-classical profile (``delta_bic``, either branch) and with its signed
kappa (sign(kappa2) sqrt|kappa2|: > 0 screening, < 0 fast decay).

The pooled rank correlation over all runs is confounded: N and the inflation
change both the contact changes and the signal-to-noise ratio of the profile.
The test is therefore made **within points** (same N, k_n, phi, drag ratio and
inflation; only the seed differs): the statistic is the mean over points of the
Spearman correlation between the seeds' contact changes and their delta_bic,
and its null distribution comes from permuting the contact changes among the
seeds of each point (``--permutations`` draws).

    python validation/plasticity_evidence.py docs/results/size-scaling/phase_map.nc \
        [more phase_map.nc ...] --out validation/results/plasticity_evidence.json

writes the JSON and, beside it, a figure (delta_bic and signed kappa against
the contact changes, one panel per stiffness).

With ``--coverage FILE ...`` (the ``coverage_joint_n<N>.json`` of
``validation/coverage.py --seed-scatter-only``) and ``--coverage-maps`` (the
phase maps of the runs those files were made from) it also sets, point by point,
the spread of the seeds' contact changes (largest over smallest) beside the
false "anomalous" calls of that point's seed-scatter nulls (single runs, joint
fits, joint fits of seed subsets), with their rank correlation over points.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import xarray as xr  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from kappamap.fit.classify import DELTA_BIC_ANOMALOUS  # noqa: E402

from common import command_line, git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
POINT = ["n_atoms", "k_n", "phi", "drag_ratio", "inflation"]
#: fewest seeds of a point for its within-point rank correlation
MIN_SEEDS = 3


def run_table(paths: list[Path]) -> pd.DataFrame:
    """One row per fitted run of every phase map: its point, delta_bic, signed kappa, contact changes."""
    frames = []
    for path in paths:
        with xr.open_dataset(path) as pm:
            df = pm[["delta_bic", "kappa2", "contacts_changed_fraction", "response"]].to_dataframe()
        df = df.dropna(subset=["delta_bic", "kappa2", "contacts_changed_fraction"]).reset_index()
        df["source"] = str(path)
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    df["signed_kappa"] = np.sign(df.kappa2) * np.sqrt(np.abs(df.kappa2))
    return df


def within_point(df: pd.DataFrame, column: str, rng: np.random.Generator, permutations: int) -> dict:
    """Mean within-point Spearman correlation of contact changes with ``column``, and its permutation p-value."""
    groups = [(g.contacts_changed_fraction.to_numpy(), g[column].to_numpy())
              for _, g in df.groupby(["source", *POINT]) if len(g) >= MIN_SEEDS]
    groups = [(x, y) for x, y in groups if np.unique(x).size > 1 and np.unique(y).size > 1]
    if not groups:
        return {"points": 0}

    def stat(pairs) -> float:
        return float(np.mean([spearmanr(x, y)[0] for x, y in pairs]))

    observed = stat(groups)
    null = np.array([stat([(rng.permutation(x), y) for x, y in groups]) for _ in range(permutations)])
    return {"points": len(groups), "runs": int(sum(len(x) for x, _ in groups)), "mean_spearman": observed,
            "null_mean": float(null.mean()), "null_sd": float(null.std()),
            "p_one_sided": float((1 + np.sum(null >= observed)) / (1 + permutations)),
            "p_two_sided": float((1 + np.sum(np.abs(null - null.mean()) >= abs(observed - null.mean())))
                                 / (1 + permutations))}


def _point_key(coordinates: dict) -> tuple:
    """(N, k_n, phi, drag ratio, inflation) of a fit row's ``coordinates`` (validation/coverage.py)."""
    return (int(coordinates["n_atoms"]), float(coordinates["k_n"]), round(float(coordinates["phi"]), 6),
            round(float(coordinates["drag_ratio"]), 9), float(coordinates["inflation_percent"]))


def null_failures_by_spread(df: pd.DataFrame, coverage_files: list[Path]) -> dict:
    """Per point: spread of the seeds' contact changes and the false calls of its seed-scatter nulls."""
    spread = {}
    for (n, k, phi, drag, inflation), g in df.groupby(["n_atoms", "k_n", "phi", "drag_ratio", "inflation"]):
        c = g.contacts_changed_fraction.to_numpy()
        if len(c) >= 2 and c.min() > 0:
            key = (int(n), float(k), round(float(phi), 6), round(float(drag), 9), float(inflation))
            spread[key] = (float(c.max() / c.min()), len(c))
    counts: dict = collections.defaultdict(collections.Counter)
    labels = {}
    for path in coverage_files:
        cov = json.loads(Path(path).read_text())
        groups = {"joint": cov["seed_scatter_joint_fits"], "single": cov["seed_scatter_single_classical_fits"],
                  "subset": [f for fits in cov.get("seed_scatter_joint_subset_fits", {}).values() for f in fits]}
        for kind, fits in groups.items():
            for f in fits:
                if f["kappa_true"] != 0:
                    continue
                key = _point_key(f["coordinates"])
                labels[key] = f["point"]
                counts[key][f"{kind}_nulls"] += 1
                counts[key][f"{kind}_false_anomalous"] += f["response"] == "anomalous"
    rows = [{"point": labels[key], "coordinates": dict(zip(("n_atoms", "k_n", "phi", "drag_ratio", "inflation"), key)),
             "seeds": spread[key][1], "contacts_changed_spread": spread[key][0],
             **{name: c[name] for name in ("joint_false_anomalous", "joint_nulls", "subset_false_anomalous",
                                           "subset_nulls", "single_false_anomalous", "single_nulls")}}
            for key, c in counts.items() if key in spread]
    if len(rows) < 3:
        return {"points": rows}
    x = [r["contacts_changed_spread"] for r in rows]
    y = [r["joint_false_anomalous"] + r["subset_false_anomalous"] + r["single_false_anomalous"] for r in rows]
    rho, p = spearmanr(x, y)
    return {"points": sorted(rows, key=lambda r: -r["contacts_changed_spread"]),
            "spearman_spread_vs_false_calls": float(rho), "p": float(p)}


def figure(df: pd.DataFrame, path: Path) -> None:
    """delta_bic and signed kappa of every run against its contact changes, a column per stiffness.

    Colour is log10 N when the runs have more than one size; with one size it is a single colour
    and N is in the titles (a colour bar of an empty range would mislabel every point).
    """
    stiffness = sorted(df.k_n.unique())
    sizes = sorted(df.n_atoms.unique())
    fig, axes = plt.subplots(2, len(stiffness), figsize=(5 * len(stiffness), 7), squeeze=False, sharex=True)
    for j, k_n in enumerate(stiffness):
        g = df[df.k_n == k_n]
        for inflation, marker in zip(sorted(g.inflation.unique()), "os^v"):
            h = g[g.inflation == inflation]
            colour = (dict(c=np.log10(h.n_atoms), cmap="viridis", vmin=np.log10(sizes[0]), vmax=np.log10(sizes[-1]))
                      if len(sizes) > 1 else {})
            for i, col in enumerate(("delta_bic", "signed_kappa")):
                sc = axes[i, j].scatter(h.contacts_changed_fraction, h[col], marker=marker, s=22,
                                        label=f"+{inflation:g} %", edgecolors="none", **colour)
        axes[0, j].axhline(DELTA_BIC_ANOMALOUS, color="k", lw=0.8, ls="--", label="threshold of 'anomalous'")
        axes[1, j].axhline(0, color="k", lw=0.8)
        axes[0, j].set_title(f"k_n = {k_n:g} lj pressure" + (f", N = {int(sizes[0])}" if len(sizes) == 1 else ""))
        axes[0, j].set_xscale("log")
        axes[0, 0].set_ylabel("delta_bic of the run (dimensionless)")
        axes[1, 0].set_ylabel("signed kappa [1/lj length]\n(> 0 screening, < 0 fast decay)")
        axes[0, j].legend(fontsize=8, loc="upper left")
    fig.supxlabel("fraction of contacts broken or made by the inflation (dimensionless)")
    if len(sizes) > 1:
        cb = fig.colorbar(sc, ax=axes, shrink=0.6)
        cb.set_label("log10 N")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("phase_maps", nargs="+", type=Path, help="phase_map.nc files")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "plasticity_evidence.json")
    ap.add_argument("--permutations", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=20261215)
    ap.add_argument("--coverage", type=Path, nargs="*", default=[],
                    help="coverage_joint_n<N>.json files of validation/coverage.py --seed-scatter-only")
    ap.add_argument("--coverage-maps", type=Path, nargs="*", default=None,
                    help="the phase maps of the runs those files were made from (default: all phase maps)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    df = run_table(args.phase_maps)
    out: dict = {"command": command_line(__file__, argv), "commit": git_commit(),
                 "runs": len(df), "min_seeds_per_point": MIN_SEEDS,
                 "contacts_changed_fraction_range": [float(df.contacts_changed_fraction.min()),
                                                     float(df.contacts_changed_fraction.max())],
                 "by_k_n": {}}
    for k_n, g in df.groupby("k_n"):
        rho, p = spearmanr(g.contacts_changed_fraction, g.delta_bic)
        out["by_k_n"][f"{k_n:g}"] = {
            "runs": len(g), "anomalous_runs": int((g.response == 1).sum()),
            "pooled_spearman_delta_bic": float(rho), "pooled_p": float(p),
            "within_point_delta_bic": within_point(g, "delta_bic", rng, args.permutations),
            "within_point_signed_kappa": within_point(g, "signed_kappa", rng, args.permutations)}
    out["by_n_atoms"] = {str(int(n)): {"within_point_delta_bic": within_point(g, "delta_bic", rng, args.permutations),
                                       "within_point_signed_kappa": within_point(g, "signed_kappa", rng,
                                                                                 args.permutations)}
                         for n, g in df.groupby("n_atoms")}
    out["all"] = {"within_point_delta_bic": within_point(df, "delta_bic", rng, args.permutations),
                  "within_point_signed_kappa": within_point(df, "signed_kappa", rng, args.permutations)}
    if args.coverage:
        maps = {str(p) for p in (args.coverage_maps or args.phase_maps)}
        out["seed_scatter_nulls_by_contact_spread"] = null_failures_by_spread(df[df.source.isin(maps)], args.coverage)
    write_results(args.out, out)
    figure(df, args.out.with_suffix(".png"))
    for k, v in [*out["by_k_n"].items(), *[(f"all, N={n}", v) for n, v in out["by_n_atoms"].items()],
                 ("all", out["all"])]:
        w, s = v["within_point_delta_bic"], v["within_point_signed_kappa"]
        print(f"k_n={k}: within-point spearman with delta_bic {w.get('mean_spearman', float('nan')):.2f} "
              f"(null {w.get('null_mean', float('nan')):.2f} +- {w.get('null_sd', float('nan')):.2f}, "
              f"p = {w.get('p_one_sided', float('nan')):.3g}, {w.get('points')} points); with signed kappa "
              f"{s.get('mean_spearman', float('nan')):.2f} (p two-sided = {s.get('p_two_sided', float('nan')):.3g})")
    nulls = out.get("seed_scatter_nulls_by_contact_spread")
    if nulls and "p" in nulls:
        print(f"seed-scatter null false calls against the spread of contact changes over {len(nulls['points'])} "
              f"points: spearman {nulls['spearman_spread_vs_false_calls']:.2f} (p = {nulls['p']:.2g})")
        for r in nulls["points"][:6]:
            print(f"  {r['point']}: spread {r['contacts_changed_spread']:.1f}, joint {r['joint_false_anomalous']}/"
                  f"{r['joint_nulls']}, subsets {r['subset_false_anomalous']}/{r['subset_nulls']}, single "
                  f"{r['single_false_anomalous']}/{r['single_nulls']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
