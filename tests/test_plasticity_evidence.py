"""validation/plasticity_evidence.py: the within-point rank test finds a relation put in seed by seed,
is blind to one that only runs between points (the confounding by N and inflation it exists to remove),
and reads real phase maps by their coordinates."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "validation"))
import plasticity_evidence as pe  # noqa: E402


def _table(rng, points: int, seeds: int, within: float, between: float) -> pd.DataFrame:
    rows = []
    for p in range(points):
        level = rng.uniform(0.01, 0.3)
        for s in range(seeds):
            c = level * np.exp(0.3 * rng.standard_normal())
            rows.append({"source": "synthetic", "n_atoms": 2000, "k_n": 2000.0, "phi": 0.6 + 0.001 * p,
                         "drag_ratio": 0.0035, "inflation": 10.0, "contacts_changed_fraction": c,
                         "delta_bic": between * level + within * np.log(c / level) + rng.standard_normal()})
    return pd.DataFrame(rows)


def test_within_point_test_finds_a_seed_by_seed_relation_and_ignores_a_between_point_one():
    rng = np.random.default_rng(3)
    related = pe.within_point(_table(rng, 30, 5, within=4.0, between=0.0), "delta_bic", rng, 400)
    assert related["points"] == 30 and related["mean_spearman"] > 0.5 and related["p_one_sided"] < 0.01
    confounded = pe.within_point(_table(rng, 30, 5, within=0.0, between=40.0), "delta_bic", rng, 400)
    assert abs(confounded["mean_spearman"]) < 3 * confounded["null_sd"] and confounded["p_one_sided"] > 0.01


def test_reads_the_committed_size_study():
    df = pe.run_table([REPO / "docs" / "results" / "size-scaling" / "phase_map.nc"])
    assert len(df) > 50 and df.contacts_changed_fraction.between(0, 1).all()
    assert set(pe.POINT) <= set(df.columns)
    assert np.allclose(np.sign(df.signed_kappa), np.sign(df.kappa2))


def test_null_failures_are_set_beside_the_spread_of_contact_changes(tmp_path):
    import json

    rows = []
    for phi, changes in ((0.60, [0.01, 0.02, 0.3]), (0.61, [0.1, 0.12, 0.11]), (0.62, [0.05, 0.06, 0.5]),
                         (0.63, [0.2, 0.21, 0.22])):
        for seed, c in enumerate(changes):
            rows.append({"source": "m", "n_atoms": 2000, "k_n": 2000.0, "phi": phi, "drag_ratio": 0.0035,
                         "inflation": 10.0, "seed": seed, "contacts_changed_fraction": c})
    df = pd.DataFrame(rows)
    label = "N=2000,k_n=2000,phi={:g},drag_ratio=0.0035,inflation=10"
    false_calls = {0.60: 3, 0.61: 0, 0.62: 4, 0.63: 0}
    fits = [{"point": label.format(phi), "kappa_true": 0.0, "response": "anomalous" if i < n else "quasi-elastic",
             "coordinates": {"n_atoms": 2000, "k_n": 2000.0, "phi": phi, "drag_ratio": 0.0035,
                             "inflation_percent": 10.0}}
            for phi, n in false_calls.items() for i in range(8)]
    path = tmp_path / "coverage_joint_n2000.json"
    path.write_text(json.dumps({"seed_scatter_joint_fits": fits, "seed_scatter_single_classical_fits": fits[:2]}))
    out = pe.null_failures_by_spread(df, [path])
    by_point = {r["point"]: r for r in out["points"]}
    assert by_point[label.format(0.60)]["contacts_changed_spread"] == pytest.approx(30.0)
    assert by_point[label.format(0.62)]["joint_false_anomalous"] == 4
    assert by_point[label.format(0.63)]["joint_nulls"] == 8
    assert by_point[label.format(0.60)]["single_nulls"] == 2 and by_point[label.format(0.60)]["single_false_anomalous"] == 2
    assert out["spearman_spread_vs_false_calls"] > 0.5
