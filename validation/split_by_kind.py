"""Joint fits of the seeds that rearranged most and of those that rearranged least, point by point.

arXiv 2209.05311 ties the anomalous response to plastic rearrangements.  At some points the
seeds differ in kind: some inflations break or make a few percent of the contacts, others
a sixth of them.  A joint fit of all seeds then averages two responses, and the seed-scatter
nulls of such a point mix them (docs/error-model.md, "Where the nulls fail").  This script
asks whether the packings that rearranged most, fitted on their own, respond anomalously.

It is a diagnostic, not a rule, and has no threshold: every point with at least
``--min-seeds`` seeds is split once, at the largest ratio between consecutive values of its
seeds' sorted contact-change fractions (``inflation.contacts_changed_fraction`` of the
records), into the seeds below ("least") and above ("most") that gap.  Each side, and the
whole point, gets the summary's own joint fit (:func:`kappamap.phasemap.fit_point`, default
fit options, the same code as ``phase_map_summary.nc``); a side of one seed gets the joint
fit of that one seed.  Points are found from the records' coordinates, never from paths.

With ``--subsets K[,K...]`` it also fits every subset of K real seeds of each point (all
compositions of the two kinds that K seeds can have; the real profiles, no injected truth)
and counts their classes: whether any ensemble drawn from a point's packings is called
screened.  Subsets of one point share seeds, so they are not independent draws.

    .venv/bin/python validation/split_by_kind.py RUNS_DIR [RUNS_DIR ...] --subsets 3,4 \
        --out validation/results/split_by_kind.json
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from kappamap.fit.core import REFUSED_LEAVE_ONE_OUT, REFUSED_SEEDS_DISAGREE
from kappamap.phasemap import exclusion_reason, fit_point, read_records
from kappamap.sizescaling import signed_kappa

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, git_commit, point_coordinates, point_label, point_of, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
#: fit fields kept per fitted side
FIELDS = ("response", "reason", "delta_bic", "kappa2", "kappa2_lo", "kappa2_hi", "kappa", "kappa_lo", "kappa_hi",
          "n_seeds_used", "kappa_heterogeneity_p", "shell_scale_max", "error_scale")


def split_at_largest_gap(fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Indices of the seeds below and above the largest ratio of consecutive sorted fractions.

    Parameters
    ----------
    fractions : ndarray, shape (n,), n >= 2
        Contact-change fractions of a point's seeds (dimensionless, > 0).

    Returns
    -------
    least, most : ndarray of int
        Indices into ``fractions`` of the two sides (sorted by fraction).
    gap : float
        The ratio at the split (dimensionless, >= 1).
    """
    order = np.argsort(fractions, kind="stable")
    ratios = fractions[order][1:] / fractions[order][:-1]
    cut = int(np.argmax(ratios)) + 1
    return order[:cut], order[cut:], float(ratios[cut - 1])


def _fit_fields(members: list[dict[str, Any]]) -> dict[str, Any]:
    fit = fit_point(members)
    out = {k: fit.get(k) for k in FIELDS}
    out["seeds"] = sorted(int(m["parameters"]["seed"]) for m in members)
    return out


def split_point(members: list[dict[str, Any]]) -> dict[str, Any]:
    """The split of one point's seeds and the joint fits of all, the least and the most rearranged."""
    fractions = np.array([float(m["inflation"]["contacts_changed_fraction"]) for m in members])
    least, most, gap = split_at_largest_gap(fractions)
    return {
        "seeds": [int(m["parameters"]["seed"]) for m in members],
        "contacts_changed_fraction": fractions.tolist(),
        "spread": float(fractions.max() / fractions.min()),
        "gap": gap,
        "all": _fit_fields(members),
        "least": _fit_fields([members[i] for i in least]),
        "most": _fit_fields([members[i] for i in most]),
    }


def signed_kappa_text(fit: dict[str, Any]) -> str:
    """The fit's signed kappa, sign(kappa2) sqrt|kappa2|, and its interval [1/lj length], as text.

    A fit's ``kappa``, ``kappa_lo`` and ``kappa_hi`` are unsigned (sqrt|kappa2|); the signed ends
    come from ``kappa2_lo`` and ``kappa2_hi``, so a fast-decay fit (kappa2 < 0) reads negative.
    """
    text = (f"signed kappa {signed_kappa(fit['kappa2']):.3g} [{signed_kappa(fit['kappa2_lo']):.3g}, "
            f"{signed_kappa(fit['kappa2_hi']):.3g}] per lj length")
    return text + (" (kappa2 < 0: fast-decay side)" if fit["kappa2"] < 0 else "")


def subset_classes(members: list[dict[str, Any]], sizes: list[int]) -> dict[str, Any]:
    """Classes of the joint fits of every subset of ``k`` seeds, for each ``k`` of ``sizes`` below the seed count."""
    out = {}
    for k in sizes:
        if k >= len(members):
            continue
        subsets = list(itertools.combinations(members, k))
        fits = [fit_point(list(sub)) for sub in subsets]
        # the subsets with strong evidence for kappa2 != 0, and what their class became
        strong = [{"seeds": sorted(int(m["parameters"]["seed"]) for m in sub), "response": f["response"],
                   "delta_bic": f["delta_bic"], "kappa2": f["kappa2"], "kappa": f["kappa"], "reason": f["reason"],
                   "refused_by": f["refused_by"]}
                  for sub, f in zip(subsets, fits) if f["delta_bic"] > f["decision_rule"]["delta_bic_anomalous"]]
        out[str(k)] = {"subsets": len(fits),
                       "responses": dict(collections.Counter(f["response"] for f in fits)),
                       "largest_delta_bic": max(f["delta_bic"] for f in fits),
                       "strong_evidence": strong}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="directories searched for result.json records")
    ap.add_argument("--min-seeds", type=int, default=4, help="fewest seeds of a point to split (default 4)")
    ap.add_argument("--subsets", default="", help="comma-separated subset sizes K to fit (default none)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "split_by_kind.json")
    args = ap.parse_args(argv)
    sizes = [int(k) for k in args.subsets.split(",") if k.strip()]
    t0 = time.perf_counter()
    commit = git_commit()
    paths = sorted(p for root in args.runs for p in root.rglob("result.json"))
    records = [r for r in read_records(paths) if "contacts_changed_fraction" in r.get("inflation", {})]
    points = collections.defaultdict(list)
    for rec in records:
        points[point_of(rec)].append(rec)
    rows = []
    for point, members in sorted(points.items(), key=lambda kv: point_label(kv[0])):
        # the seeds the summary fits (converged, jammed), with a positive contact change
        usable = [m for m in members if not exclusion_reason(m)
                  and math.isfinite(m["inflation"]["contacts_changed_fraction"])
                  and m["inflation"]["contacts_changed_fraction"] > 0]
        if len(usable) < args.min_seeds:
            continue
        row = {"point": point_label(point), "coordinates": point_coordinates(point), **split_point(usable)}
        if sizes:
            row["subsets"] = subset_classes(usable, sizes)
        rows.append(row)
        print(f"{row['point']}: spread {row['spread']:.1f}, gap {row['gap']:.1f}", flush=True)
        for k, sub in row.get("subsets", {}).items():
            print(f"  every {k} of {len(usable)} seeds: {sub['responses']}, largest delta_bic "
                  f"{sub['largest_delta_bic']:.1f}", flush=True)
        for side in ("all", "least", "most"):
            f = row[side]
            print(f"  {side:5s} seeds {f['seeds']}: {f['response']}, delta_bic {f['delta_bic']:.1f}, "
                  f"{signed_kappa_text(f)}" + (f" ({f['reason']})" if f["reason"] else ""), flush=True)

    def responses(side: str) -> dict[str, int]:  # the classes of one side, where it has 2+ seeds
        return dict(collections.Counter(r[side]["response"] for r in rows if len(r[side]["seeds"]) >= 2))

    both = [r for r in rows if min(len(r["least"]["seeds"]), len(r["most"]["seeds"])) >= 2]
    summary = {
        "points": len(rows),
        "responses_all": dict(collections.Counter(r["all"]["response"] for r in rows)),
        "responses_least_rearranged": responses("least"),
        "responses_most_rearranged": responses("most"),
        "points_with_2_seeds_each_side": len(both),
        "most_rearranged_larger_delta_bic": sum(r["most"]["delta_bic"] > r["least"]["delta_bic"] for r in both),
        "largest_delta_bic_most_rearranged": max((r["most"]["delta_bic"] for r in rows
                                                  if len(r["most"]["seeds"]) >= 2), default=None),
    }
    for k in map(str, sizes):
        subs = [r["subsets"][k] for r in rows if k in r["subsets"]]
        total: collections.Counter = collections.Counter()
        for sub in subs:
            total.update(sub["responses"])
        strong = [x for sub in subs for x in sub["strong_evidence"]]
        summary[f"subsets_of_{k}"] = {"points": len(subs), "subsets": sum(x["subsets"] for x in subs),
                                      "responses": dict(total),
                                      "strong_evidence": len(strong),
                                      "strong_evidence_responses": dict(collections.Counter(
                                          x["response"] for x in strong)),
                                      "strong_evidence_only_with_one_seed": sum(
                                          x["refused_by"] == REFUSED_LEAVE_ONE_OUT for x in strong),
                                      "strong_evidence_seeds_disagree": sum(
                                          x["refused_by"] == REFUSED_SEEDS_DISAGREE for x in strong),
                                      "largest_delta_bic": max((x["largest_delta_bic"] for x in subs), default=None)}
    write_results(args.out, {
        "command": command_line(__file__, argv),
        "commit": commit,
        "records": len(records),
        "min_seeds": args.min_seeds,
        "subset_sizes": sizes,
        "units": "kappa, kappa_lo, kappa_hi in 1/lj length; kappa2 in 1/lj length^2; the rest dimensionless",
        "summary": summary,
        "points": rows,
        "seconds": time.perf_counter() - t0,
    })
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
