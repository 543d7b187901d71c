"""The decision rules' measured error rates, condensed for the report (``src/kappamap/data/calibration.json``).

The HTML report states, beside the classification rule, how often each rule calls a
classical truth anomalous and how often its kappa interval covers an injected truth.
Those numbers are read from the committed validation results (never typed by hand):
for a single run and for the joint fit of a point's seeds, at N = 4000 (the damped-MD
seed-scatter sweep) and at the paper's size N = 42876, on both kinds of real-noise
nulls (surrogates and the seed scatter), at N = 42876 also on surrogates of new packings
(out of sample), and the rule on Gaussian nulls at every N.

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

#: (rule, N) -> (surrogate file, seed-scatter file, the seed-scatter entry)
SOURCES = {
    ("single run", 4000): ("calibration.json", "coverage_n4000.json", "seed_scatter_single"),
    ("single run", 42876): ("calibration_n42876.json", "coverage_joint_n42876.json", "seed_scatter_single"),
    ("joint fit", 4000): ("calibration_joint_n4000.json", "coverage_seed_scatter_shellvar_n4000.json",
                          "seed_scatter_joint"),
    ("joint fit", 42876): ("calibration_joint_n42876.json", "coverage_joint_n42876.json", "seed_scatter_joint"),
}

#: (rule, N) -> surrogates of new packings the rules never saw, cleaned to match their seeds' noise
#: (``--l-remove match``): the out-of-sample checks beside the sets above, one per case, each as
#: (key in the calibration file, results file)
NEW_PACKINGS = {
    ("single run", 42876): (("surrogates_new_packings", "calibration_match_replica_n42876.json"),
                            ("surrogates_new_packings_stiff", "calibration_match_stiff_replica_n42876.json")),
    ("joint fit", 42876): (("surrogates_new_packings", "calibration_joint_match_replica_n42876.json"),
                           ("surrogates_new_packings_stiff", "calibration_joint_match_stiff_replica_n42876.json")),
}
#: what the report calls those nulls (docs/results/size-n42876-replica, size-n42876-stiff-replica)
NEW_PACKINGS_LABELS = {
    "surrogates_new_packings": "surrogates of 8 new packings of the soft case (out of sample)",
    "surrogates_new_packings_stiff": "surrogates of 8 new packings of the stiff case (out of sample)",
}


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
    for (rule, n_atoms), sets in NEW_PACKINGS.items():
        for key, new_file in sets:
            new = load(new_file)
            rules[rule][str(n_atoms)][key] = {**_surrogates(new), "label": NEW_PACKINGS_LABELS[key]}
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
