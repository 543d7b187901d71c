"""The decision rules' measured error rates, condensed for the report (``src/kappamap/data/calibration.json``).

The HTML report states, beside the classification rule, how often each rule calls a
classical truth anomalous and how often its kappa interval covers an injected truth.
Those numbers are read from the committed validation results (never typed by hand):
for a single run and for the joint fit of a point's seeds, at N = 4000 (the damped-MD
seed-scatter sweep) and at every size of the FIRE size study (N = 2000 to the paper's
42876), on both kinds of real-noise nulls (surrogates and the seed scatter), on surrogates
of new packings at every size (out of sample), and the rule on Gaussian nulls at every N.

Run after regenerating any of the files below (``tests/test_calibration_summary.py``
fails while the package's copy differs from what this script makes):

    .venv/bin/python validation/calibration_summary.py
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
OUT = HERE.parent / "src" / "kappamap" / "data" / "calibration.json"
KAPPAS = ("0.3", "0.5", "0.8")

#: the sizes of the FIRE size study, calibrated on its own packings (validation/calibrate.py,
#: calibrate_joint.py, coverage.py --seed-scatter-only; docs/error-model.md)
SIZE_STUDY = (2000, 5000, 10000, 20000, 42876)

#: (rule, N) -> (surrogate file, seed-scatter file, the seed-scatter entry).  N = 4000 is the
#: damped-MD seed-scatter sweep the rule was first calibrated on.
SOURCES = {
    ("single run", 4000): ("calibration.json", "coverage_n4000.json", "seed_scatter_single"),
    ("joint fit", 4000): ("calibration_joint_n4000.json", "coverage_seed_scatter_shellvar_n4000.json",
                          "seed_scatter_joint"),
    **{("single run", n): (f"calibration_n{n}.json", f"coverage_joint_n{n}.json", "seed_scatter_single")
       for n in SIZE_STUDY},
    **{("joint fit", n): (f"calibration_joint_n{n}.json", f"coverage_joint_n{n}.json", "seed_scatter_joint")
       for n in SIZE_STUDY},
}

#: the new packings of every size (docs/results/*-replica): sets the rules never saw, their
#: surrogates cleaned to match their seeds' noise (``--l-remove match``), as N -> tuple of
#: (key in the calibration file, results file stem, what the report calls them); the results
#: files are ``calibration_<stem>_n<N>.json`` (single run) and ``calibration_joint_<stem>_n<N>.json``
NEW_PACKINGS = {
    2000: (("surrogates_new_packings", "match_replica", "surrogates of 8 new packings per case (out of sample)"),),
    4000: (("surrogates_new_packings", "match_replica",
            "surrogates of new packings of the seed-scatter sweep (out of sample)"),),
    5000: (("surrogates_new_packings", "match_replica", "surrogates of 8 new packings per case (out of sample)"),
           ("surrogates_new_packings_second", "match_replica2",
            "surrogates of a second set of 8 new packings per case (out of sample)")),
    10000: (("surrogates_new_packings", "match_replica", "surrogates of 8 new packings per case (out of sample)"),),
    20000: (("surrogates_new_packings", "match_replica", "surrogates of 8 new packings per case (out of sample)"),),
    42876: (("surrogates_new_packings", "match_replica",
             "surrogates of 8 new packings of the soft case (out of sample)"),
            ("surrogates_new_packings_stiff", "match_stiff_replica",
             "surrogates of 8 new packings of the stiff case (out of sample)")),
}
RULE_FILE_PREFIX = {"single run": "calibration_", "joint fit": "calibration_joint_"}


def _count(entry: dict) -> dict:
    return {"count": int(entry["count"]), "n": int(entry["n"])}


def _surrogates(d: dict) -> dict:
    rates = d["rates"]
    return {"false_anomalous": _count(rates["classical"]["anomalous"]),
            "power": {k: _count(rates[f"kappa={k}"]["anomalous"]) for k in KAPPAS},
            "coverage": {k: _count(rates[f"kappa={k}"]["coverage"]) for k in KAPPAS},
            "l_remove": d.get("l_remove")}


def _seed_scatter(entry: dict) -> dict:
    return {"false_anomalous": _count(entry["classical"]["false_anomalous"]),
            "power": {k: _count(entry["by_kappa_true"][k]["anomalous"]) for k in KAPPAS},
            "coverage": {k: _count(entry["by_kappa_true"][k]["coverage"]) for k in KAPPAS}}


def build(results: Path = RESULTS) -> dict:
    """The condensed calibration from the results files in ``results``."""
    def load(name: str) -> dict:
        return json.loads((results / name).read_text())

    rules: dict = {}
    sources: dict = {}
    for (rule, n_atoms), (sur_file, seed_file, key) in SOURCES.items():
        sur, seed = load(sur_file), load(seed_file)
        rules.setdefault(rule, {})[str(n_atoms)] = {"surrogates": _surrogates(sur),
                                                   "seed_scatter": _seed_scatter(seed[key])}
        sources[sur_file], sources[seed_file] = sur.get("commit"), seed.get("commit")
    for n_atoms, sets in NEW_PACKINGS.items():
        for rule, prefix in RULE_FILE_PREFIX.items():
            for key, stem, label in sets:
                new_file = f"{prefix}{stem}_n{n_atoms}.json"
                new = load(new_file)
                rules[rule][str(n_atoms)][key] = {**_surrogates(new), "label": label}
                sources[new_file] = new.get("commit")
    gauss = load("gaussian_nulls.json")["sizes"]
    gaussian = {n: {"false_anomalous": _count(row["classical"]["anomalous"]),
                    "coverage": {k: _count(row[f"kappa={k}"]["coverage"]) for k in KAPPAS}}
                for n, row in gauss.items()}
    sources["gaussian_nulls.json"] = load("gaussian_nulls.json").get("commit")
    return {"description": "false anomalous calls on classical truth, power and kappa-interval coverage "
                           "(counts) of the decision rules on real-noise nulls; docs/error-model.md",
            "rules": rules, "gaussian_nulls": gaussian, "sources": sources}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(build(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
