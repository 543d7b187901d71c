"""The phase map's one-step table-to-Dataset construction against xarray's own from_dataframe."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from kappamap.phasemap import dataset_from_table


def _table(drop: int, rng: np.random.Generator) -> pd.DataFrame:
    k_n, phi, seed = np.meshgrid([2000.0, 2e4, 2e5], [0.65, 0.7], [3, 1, 2], indexing="ij")
    table = pd.DataFrame({"k_n": k_n.ravel(), "phi": phi.ravel(), "seed": seed.ravel()})
    table["kappa"] = rng.normal(size=len(table))
    table["count"] = rng.integers(0, 100, len(table))
    table["jammed"] = rng.random(len(table)) < 0.5
    table["reason"] = [f"reason {i}" if i % 3 else "" for i in range(len(table))]
    table = table.sample(frac=1.0, random_state=1)  # records arrive in any order
    return table.iloc[drop:].set_index(["k_n", "phi", "seed"])


@pytest.mark.parametrize("drop", [0, 1, 5], ids=["full grid", "one cell missing", "five missing"])
def test_the_one_step_construction_equals_from_dataframe(drop):
    table = _table(drop, np.random.default_rng(drop))
    expected = xr.Dataset.from_dataframe(table)
    got = dataset_from_table(table)
    assert got.identical(expected)
    assert list(got.data_vars) == list(expected.data_vars)
    for name in expected.variables:
        assert got[name].dtype == expected[name].dtype, name  # int kept on a full grid, promoted with gaps


def test_a_table_without_a_multiindex_takes_the_general_path():
    table = pd.DataFrame({"case": ["a", "b"], "value": [1.0, 2.0]}).set_index("case")
    assert dataset_from_table(table).identical(xr.Dataset.from_dataframe(table))
