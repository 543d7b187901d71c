"""validation/plasticity_evidence.py: the within-point rank test finds a relation put in seed by seed,
is blind to one that only runs between points (the confounding by N and inflation it exists to remove),
and reads real phase maps by their coordinates."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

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
