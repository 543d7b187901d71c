"""The single-run rule's threshold against N, read from the committed null calibrations (no fit).

For every system size with a surrogate calibration (``calibration_n<N>.json``; at N = 4000
``calibration.json``) and seed-scatter nulls (``coverage_joint_n<N>.json``), this lists,
for each delta_bic threshold of the surrogates' scan, the false-anomalous rate on the
surrogates and on the seed scatter and the surrogates' power at kappa = 0.3 / 0.5 / 0.8
per lj length, and the smallest threshold of the scan at which both kinds of nulls are at
or below 5 % and 2 %.  A threshold above the rule's 8 only removes calls, so on the seed
scatter the count above a threshold is that of the single classical fits called anomalous
whose delta_bic exceeds it (``seed_scatter_single_classical_fits``; not stored at
N = 4000, where only the rule's own threshold is counted).

It is a summary for choosing a size-dependent threshold, not one: the thresholds are the
in-sample minima of these nulls, and at N = 42876 they rest on the two soft points whose
packings rearranged unequally (docs/error-model.md).  How such a choice does out of sample
is measured by leaving out one point at a time (the seed scatter only): the threshold is
chosen on the other points' nulls and the left-out point's false calls are counted.

    .venv/bin/python validation/threshold_by_n.py [--out validation/results/threshold_by_n.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibration_summary import KAPPAS, SOURCES  # noqa: E402
from common import command_line, git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
TARGETS = (0.05, 0.02)


def size_files(n_atoms: int) -> tuple[str, str]:
    """The surrogate and seed-scatter files of one size (the report's own where it names them)."""
    named = SOURCES.get(("single run", n_atoms))
    return named[:2] if named else (f"calibration_n{n_atoms}.json", f"coverage_joint_n{n_atoms}.json")


def size_rows(surrogates: dict, seed_scatter: dict) -> dict:
    """The scan of one size: per threshold both nulls' false-anomalous rates and the power; the smallest passing."""
    single = seed_scatter["seed_scatter_single"]["classical"]
    n_seed = int(single["false_anomalous"]["n"])
    fits = seed_scatter.get("seed_scatter_single_classical_fits") or []
    rule = float(surrogates.get("rule_delta_bic_anomalous", 8.0))
    rows = []
    for row in surrogates["threshold_scan"]:
        t = float(row["delta_bic_threshold"])
        if t < rule:  # below the rule's threshold the stored classes do not tell a call
            continue
        if fits:
            seed_count = sum(f["response"] == "anomalous" and f["delta_bic"] > t for f in fits)
        else:
            seed_count = int(single["false_anomalous"]["count"]) if t == rule else None
        rows.append({"delta_bic_threshold": t,
                     "surrogates_false_anomalous": row["false_anomalous"]["rate"],
                     "surrogates_false_anomalous_err": max(row["false_anomalous"]["err"],
                                                           row["false_anomalous"].get("err_between_runs", 0.0)),
                     "seed_scatter_false_anomalous": None if seed_count is None else seed_count / n_seed,
                     "seed_scatter_false_anomalous_count": seed_count, "seed_scatter_nulls": n_seed,
                     **{f"surrogates_power_kappa={k}": row[f"power_kappa={k}"]["rate"] for k in KAPPAS}})
    smallest = {}
    for target in TARGETS:
        ok = [r["delta_bic_threshold"] for r in rows if r["surrogates_false_anomalous"] <= target
              and r["seed_scatter_false_anomalous"] is not None and r["seed_scatter_false_anomalous"] <= target]
        smallest[f"{target:g}"] = min(ok) if ok else None
    thresholds = [r["delta_bic_threshold"] for r in rows]
    held_out = ({f"{target:g}": held_out_by_point(fits, thresholds, target) for target in TARGETS}
                if fits else None)
    return {"rule_delta_bic_anomalous": rule, "scan": rows, "smallest_threshold_both_nulls": smallest,
            "seed_scatter_held_out_by_point": held_out, "surrogate_l_remove": surrogates.get("l_remove")}


def held_out_by_point(fits: list[dict], thresholds: list[float], target: float) -> dict:
    """Each point's seed-scatter false calls at the threshold chosen without it.

    For every point, the smallest of ``thresholds`` at which the other points' classical
    single fits are called anomalous in at most ``target`` of their nulls; then that point's
    own calls above it.  The sum over points is an out-of-sample false-anomalous rate of a
    threshold chosen on these nulls (the seed scatter only: the surrogate files do not keep
    their fits).
    """
    points = sorted({f["point"] for f in fits})
    rows, calls, nulls = {}, 0, 0

    def count(fs, t):
        return sum(f["response"] == "anomalous" and f["delta_bic"] > t for f in fs)

    for point in points:
        own = [f for f in fits if f["point"] == point]
        rest = [f for f in fits if f["point"] != point]
        chosen = next((t for t in thresholds if rest and count(rest, t) <= target * len(rest)), None)
        own_calls = None if chosen is None else count(own, chosen)
        rows[point] = {"threshold": chosen, "false_anomalous": own_calls, "nulls": len(own)}
        if own_calls is not None:
            calls, nulls = calls + own_calls, nulls + len(own)
    return {"target": target, "false_anomalous": calls, "nulls": nulls,
            "points_without_threshold": sum(r["threshold"] is None for r in rows.values()), "by_point": rows}


def build(results: Path = RESULTS) -> dict:
    sizes = {}
    for path in sorted(results.glob("calibration_n*.json")) + [results / "calibration.json"]:
        sur = json.loads(path.read_text())
        n_atoms = int(sur["n_atoms"])
        sur_name, seed_name = size_files(n_atoms)
        seed_path = results / seed_name
        if path.name != sur_name or not seed_path.exists():
            continue
        sizes[str(n_atoms)] = {"files": [path.name, seed_path.name],
                               **size_rows(sur, json.loads(seed_path.read_text()))}
    return dict(sorted(sizes.items(), key=lambda kv: int(kv[0])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=RESULTS / "threshold_by_n.json")
    args = ap.parse_args(argv)
    sizes = build()
    for n, size in sizes.items():
        print(f"N={n}: smallest threshold with both nulls <= 5 %: {size['smallest_threshold_both_nulls']['0.05']}, "
              f"<= 2 %: {size['smallest_threshold_both_nulls']['0.02']}")
        held = size["seed_scatter_held_out_by_point"]
        if held:
            print("  seed scatter, threshold chosen without each point, that point's false calls: " + ", ".join(
                f"<= {100 * float(t):g} %: {h['false_anomalous']}/{h['nulls']}"
                + (f" ({h['points_without_threshold']} points with no threshold left out)"
                   if h["points_without_threshold"] else "") for t, h in held.items()))
        for r in size["scan"]:
            seed = ("-" if r["seed_scatter_false_anomalous"] is None else
                    f"{r['seed_scatter_false_anomalous_count']}/{r['seed_scatter_nulls']}")
            print(f"  delta_bic > {r['delta_bic_threshold']:4g}: surrogates {100 * r['surrogates_false_anomalous']:5.1f} % "
                  f"seed scatter {seed:>7}  power " +
                  " / ".join(f"{r[f'surrogates_power_kappa={k}']:.2f}" for k in KAPPAS))
    write_results(args.out, {"command": command_line(__file__, argv),
                             "commit": git_commit(), "units": "rates and powers are fractions; delta_bic dimensionless",
                             "targets": list(TARGETS), "sizes": sizes})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
