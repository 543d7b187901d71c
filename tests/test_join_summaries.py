"""validation/join_summaries.py: summaries joined by coordinates, on a committed real summary."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))
from join_summaries import JoinError, join_summaries, main  # noqa: E402

SUMMARY = REPO / "docs" / "results" / "size-pressure-n42876" / "phase_map_summary.nc"


@pytest.fixture(scope="module")
def summary():
    with xr.open_dataset(SUMMARY) as ds:
        return ds.load()


def test_a_summary_split_by_size_joins_back_to_itself(summary):
    base, new = summary.sel(n_atoms=[2000, 5000, 10000, 42876]), summary.sel(n_atoms=[20000])
    joined = join_summaries(base, new)
    for name in summary.data_vars:
        assert joined[name].equals(summary[name]), name
        assert joined[name].attrs == summary[name].attrs
    info = json.loads(joined.attrs["joined_from"])
    assert {(p["n_atoms"], p["inflation"]) for p in info["points_from_new"]} == {(20000, 10.0), (20000, 30.0)}
    assert info["points_replaced"] == [] and info["curves_mixed"] == 0


def test_a_point_in_both_is_refused_unless_replaced(summary):
    new = summary.sel(n_atoms=[20000]).copy()
    new["delta_bic"] = new["delta_bic"] + 1.0
    with pytest.raises(JoinError, match="2 point"):
        join_summaries(summary, new)
    joined = join_summaries(summary, new, replace=True)
    point = dict(n_atoms=20000, phi=0.644)
    np.testing.assert_array_equal(joined.delta_bic.sel(point).values, summary.delta_bic.sel(point).values + 1.0)
    other = dict(n_atoms=5000, phi=0.634)
    np.testing.assert_array_equal(joined.delta_bic.sel(other).values, summary.delta_bic.sel(other).values)
    assert len(json.loads(joined.attrs["joined_from"])["points_replaced"]) == 2


def test_a_curve_of_two_summaries_has_no_crossover(summary):
    """A new phi at a size whose other phi come from the base: that curve's p_star is not reused."""
    new = summary.sel(n_atoms=[20000], phi=[0.644]).assign_coords(phi=[0.650])
    joined = join_summaries(summary, new)
    curve = joined.sel(n_atoms=20000, k_n=2000.0, drag_ratio=0.0035)
    assert np.isnan(curve.p_star).all()
    assert all("two summaries" in str(r) for r in curve.p_star_reason.values)
    assert joined.n_seeds.sel(n_atoms=20000, phi=0.650).notnull().all()
    kept = joined.sel(n_atoms=5000, k_n=2000.0, drag_ratio=0.0035)
    assert (kept.p_star_reason.values == summary.sel(n_atoms=5000, k_n=2000.0, drag_ratio=0.0035).p_star_reason.values).all()


def test_summaries_of_different_fits_are_not_joined(summary):
    new = summary.sel(n_atoms=[20000]).copy()
    new.attrs["fit_radii"] = "floating"
    with pytest.raises(JoinError, match="fit_radii"):
        join_summaries(summary.sel(n_atoms=[2000]), new)


def test_console_script_writes_the_join_and_refuses_a_conflict(summary, tmp_path, capsys):
    base, new = tmp_path / "base.nc", tmp_path / "new.nc"
    summary.sel(n_atoms=[2000, 5000]).to_netcdf(base)
    summary.sel(n_atoms=[5000, 20000]).to_netcdf(new)
    assert main([str(base), str(new), "--out", str(tmp_path / "out.nc")]) == 2
    assert "in both summaries" in capsys.readouterr().err and not (tmp_path / "out.nc").exists()
    assert main([str(base), str(new), "--out", str(tmp_path / "out.nc"), "--replace"]) == 0
    with xr.open_dataset(tmp_path / "out.nc") as out:
        assert sorted(out.n_atoms.values.tolist()) == [2000, 5000, 20000]
        assert "join_summaries.py" in out.attrs["joined_by"]
