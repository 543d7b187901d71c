import pandas as pd
import pytest

from kappamap.sweep import RUN_KEYS, derive_seeds, pack_id, run_table, sweep_seeds

SWEEP = dict(n_atoms=[500], k_n=[2000.0, 2e5], phi=[0.65], inflation=[10.0, 30.0],
             drag_ratio=[0.0035], seeds=[1, 2], n_seeds=0)


def test_grid_size_and_ids():
    table = run_table(SWEEP)
    assert len(table) == 2 * 2 * 2
    assert table["pack_id"].nunique() == 4
    assert "n_atoms~500/k_n~200000/phi~0.6500/drag_ratio~0.0035/seed~1/inflation~30.00" in table.index


def test_equal_numbers_give_equal_points():
    a = pack_id(dict(n_atoms=500, k_n=2e5, phi=0.65, drag_ratio=0.0035, seed=1))
    b = pack_id(dict(n_atoms=500, k_n=200000.0, phi=0.650, drag_ratio=0.00350, seed=1))
    assert a == b
    doubled = run_table({**SWEEP, "k_n": [2000.0, 2e5, 200000.0, 2000]})
    assert len(doubled) == len(run_table(SWEEP))


def test_stored_values_are_the_path_values():
    table = run_table({**SWEEP, "phi": [0.6500001]})
    assert table["phi"].unique().tolist() == [0.65]


def test_extra_points_are_added_and_deduplicated():
    extra = pd.DataFrame([dict(n_atoms=500, k_n=5000.0, phi=0.7, drag_ratio=0.0035, seed=9, inflation=20.0),
                          dict(n_atoms=500, k_n=2000.0, phi=0.65, drag_ratio=0.0035, seed=1, inflation=10.0)])
    table = run_table(SWEEP, extra)
    assert len(table) == 9
    with pytest.raises(ValueError, match="lacks columns"):
        run_table(SWEEP, extra.drop(columns="seed"))


def test_derived_seeds_are_reproducible_and_valid():
    seeds = derive_seeds(50, 2022)
    assert seeds == derive_seeds(50, 2022)
    assert len(set(seeds)) == 50 and all(0 < s < 900_000_000 for s in seeds)
    assert derive_seeds(3, 2022) == seeds[:3]  # more seeds only add points
    assert sweep_seeds({"seeds": [5], "n_seeds": 2, "master_seed": 2022}) == [5, *seeds[:2]]


def test_run_keys_cover_the_phase_map_dims():
    from kappamap.phasemap import DIMS

    assert set(RUN_KEYS) == set(DIMS)


def test_expected_cost_ranks_jobs_like_the_measured_costs():
    """The priority model against bench/results/near_jamming.json: its Spearman rank correlation
    with the measured seconds of the packings and of the inflations is clearly positive, and it
    grows towards jamming, with N, and (compression) with k_n."""
    import json
    from pathlib import Path

    import numpy as np

    from kappamap.sweep import expected_seconds

    assert expected_seconds(2000, 2000.0, 0.62) > expected_seconds(2000, 2000.0, 0.70)
    assert expected_seconds(4000, 2000.0, 0.65) > expected_seconds(2000, 2000.0, 0.65)
    assert expected_seconds(2000, 2e5, 0.65) > expected_seconds(2000, 2000.0, 0.65)
    assert expected_seconds(4000, 2000.0, 0.63, 10.0) > expected_seconds(2000, 2000.0, 0.63, 10.0)
    rows = json.loads((Path(__file__).parents[1] / "bench" / "results" / "near_jamming.json").read_text())["rows"]
    rows = [r for r in rows if r["jammed"] is not False and r["pressure_over_k_n"] > 1e-8]

    def rank_correlation(a, b):
        ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
        return float(np.corrcoef(ra, rb)[0, 1])

    pack = [expected_seconds(r["n_atoms"], r["k_n"], r["phi"]) for r in rows]
    assert rank_correlation(pack, [r["pack_total_s"] for r in rows]) > 0.5
    infl = [expected_seconds(r["n_atoms"], r["k_n"], r["phi"], 30.0) for r in rows]
    assert rank_correlation(infl, [r["infl30_total_s"] for r in rows]) > 0.5
