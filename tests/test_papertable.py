"""The paper table (kappamap.papertable) on synthetic records with known answers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from kappamap.cli import main
from kappamap.models import classical_from_d0, screened_from_d0
from kappamap.papertable import (PAPER_CASES, RADII, build_paper_table, case_slug, paper_table_markdown,
                                 write_paper_table)

R = np.arange(1.5, 23.5, 1.0)  # shell radii, lj length
R_WALL = 24.3  # lj length
R_IN_PHYS = 0.65  # inflated radius at +30 %, lj length
D_IMPOSED = R_IN_PHYS * (1 - 1 / 1.3)  # 0.15 lj length
STIFF, SOFT_10, SOFT_647, SOFT_649 = PAPER_CASES[:4]


def record(case, seed, d_r, sem):
    n = len(R)
    return {
        "parameters": {"n_atoms": case.n_atoms, "k_n": case.k_n, "phi": case.phi, "drag_ratio": 0.0035,
                       "seed": seed},
        "inflation": {"inflation_percent": case.inflation},
        "converged": True,
        "profile": {"r": R.tolist(), "r_mean": R.tolist(), "r_std": [0.0] * n, "d_r": list(map(float, d_r)),
                    "d_r_sem": list(map(float, sem)), "count": [200.0] * n, "r_out": R_WALL,
                    "r_in": R_IN_PHYS},
    }


#: truths (not the paper's values): the stiff case classical with its zero beyond the wall,
#: the soft phi = 0.649 case screened with kappa = 0.5 and its zero at the wall.
STIFF_R_OUT, STIFF_R_IN = 1.03 * R_WALL, 0.8
SOFT_KAPPA, SOFT_R_IN = 0.5, 0.7


def synthetic_records():
    rng = np.random.default_rng(3)
    stiff = classical_from_d0(R, D_IMPOSED, STIFF_R_IN, STIFF_R_OUT)
    soft = screened_from_d0(R, D_IMPOSED, SOFT_KAPPA**2, SOFT_R_IN, R_WALL)
    records = [record(STIFF, s, stiff, np.full(R.size, 1e-5)) for s in (1, 2)]
    sem = np.full(R.size, 3e-4)
    records += [record(SOFT_649, s, soft + rng.normal(0, sem), sem) for s in (1, 2, 3)]
    return records  # no runs of the other cases


@pytest.fixture(scope="module")
def table():
    return build_paper_table(synthetic_records())


def test_every_case_and_both_fit_modes_are_rows(table):
    assert list(table["case"].values) == [c.name for c in PAPER_CASES]
    assert list(table["radii"].values) == list(RADII)
    assert table.sel(case=STIFF.name)["n_seeds"].item() == 2
    assert table.sel(case=SOFT_649.name)["n_seeds"].item() == 3
    for case in (SOFT_10, SOFT_647):
        assert table.sel(case=case.name)["n_seeds"].item() == 0
        assert set(table.sel(case=case.name)["response"].values) == {"not run"}
    assert table.sel(case=SOFT_649.name)["paper_kappa"].item() == SOFT_649.kappa  # beside, unchanged


def test_floating_mode_recovers_the_stiff_truth_and_the_paper_d0_is_the_closed_form(table):
    f = table.sel(case=STIFF.name, radii="floating")
    assert f["response"].item() == "quasi-elastic"
    assert f["r_out_model"].item() == pytest.approx(STIFF_R_OUT, abs=1e-3)
    assert f["r_in_fit"].item() == pytest.approx(STIFF_R_IN, abs=1e-3)
    expected = float(classical_from_d0(STIFF.r_in, D_IMPOSED, STIFF_R_IN, STIFF_R_OUT))
    assert f["d0_at_paper_r_in"].item() == pytest.approx(expected, rel=1e-4)
    # the physical mode cannot put the zero beyond the wall: its classical fit is poor
    p = table.sel(case=STIFF.name, radii="physical")
    assert p["response"].item() != "quasi-elastic"
    assert p["r_out_model"].item() == pytest.approx(R_WALL)


def test_soft_case_is_screened_in_both_modes_with_kappa_near_the_truth(table):
    for radii in RADII:
        f = table.sel(case=SOFT_649.name, radii=radii)
        assert f["response"].item() == "anomalous", radii
        assert f["kappa"].item() == pytest.approx(SOFT_KAPPA, abs=0.02), radii
        assert f["kappa_lo"].item() <= f["kappa"].item() <= f["kappa_hi"].item()
    assert table.sel(case=SOFT_649.name, radii="floating")["r_in_fit"].item() == pytest.approx(SOFT_R_IN, abs=0.05)


def test_written_files_agree(table, tmp_path):
    nc, csv, md = write_paper_table(table, tmp_path / "paper_table")
    back = xr.load_dataset(nc)
    assert list(back["response"].values.ravel()) == list(table["response"].values.ravel())
    assert back["kappa"].attrs["units"] == "1 / lj length"
    frame = pd.read_csv(csv)
    assert len(frame) == len(PAPER_CASES) * len(RADII)
    row = frame[(frame["case"] == SOFT_649.name) & (frame["radii"] == "floating")].iloc[0]
    assert row["kappa"] == pytest.approx(table.sel(case=SOFT_649.name, radii="floating")["kappa"].item())
    text = md.read_text()
    assert "arXiv 2209.05311" in text
    missing = len(PAPER_CASES) - 2  # the synthetic records hold only the stiff and phi = 0.649 +30 % cases
    assert text.count("| not run |") == 2 * missing  # two modes each
    # the kappa of a fit on the modified Bessel branch is marked as such, and only that one
    negative = int((table["kappa2"] < 0).sum())
    assert text.count("kappa^2 < 0") == negative
    flipped = table.copy(deep=True)
    flipped["kappa2"] = flipped["kappa2"].where(flipped["kappa2"].isnull(), -0.01)
    assert paper_table_markdown(flipped).count("kappa^2 < 0") == int((flipped["response"] != "not run").sum())


def test_paper_table_command_from_result_records(tmp_path):
    paths = []
    for i, rec in enumerate(synthetic_records()):
        path = tmp_path / f"run{i}" / "result.json"
        path.parent.mkdir()
        path.write_text(json.dumps(rec))
        paths.append(str(path))
    assert main(["paper-table", *paths, "--out", str(tmp_path / "table")]) == 0
    assert (tmp_path / "table.md").is_file() and (tmp_path / "table.csv").is_file()
    assert main(["paper-table", *paths, "--out", str(tmp_path / "missing" / "table")]) == 2
    # figures only for the cases that have runs (the stiff and the phi = 0.649 +30 % case)
    assert main(["paper-table", *paths, "--out", str(tmp_path / "fig"), "--figures"]) == 0
    drawn = sorted(p.name for p in tmp_path.glob("fig_*.png"))
    assert drawn == sorted(f"fig_{case_slug(c)}.png" for c in (STIFF, SOFT_649))


def test_runs_of_two_drag_ratios_are_refused():
    records = synthetic_records()
    records[0]["parameters"]["drag_ratio"] = 0.01
    with pytest.raises(ValueError, match="drag ratios"):
        build_paper_table(records)


def test_paper_table_command_from_a_phase_map(tmp_path, monkeypatch):
    from kappamap.phasemap import build_phase_map, read_records, write_netcdf

    monkeypatch.chdir(tmp_path)  # run_dir is relative to the workflow's directory
    paths = []
    for i, rec in enumerate(synthetic_records()):
        path = Path("results") / "runs" / f"run{i}" / "result.json"
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps(rec))
        paths.append(path)
    write_netcdf(build_phase_map(read_records(paths)), "results/phase_map.nc")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["paper-table", str(tmp_path / "results" / "phase_map.nc"), "-d", str(tmp_path),
                 "--out", str(tmp_path / "table")]) == 0
    table = xr.load_dataset(tmp_path / "table.nc")
    assert table.sel(case=SOFT_649.name)["n_seeds"].item() == 3
    assert table.sel(case=SOFT_649.name, radii="floating")["response"].item() == "anomalous"
