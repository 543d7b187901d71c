"""The summary's joint fits in worker processes give the serial summary (build_summary workers=2).

Real seed profiles of tests/data (LAMMPS runs at N = 4000 and 2000, 8 seeds each, with
their shell covariances), put at distinct coordinates as in bench/bench_aggregation.py.
The parallel summary must be identical to the serial one, with the same failure where a
point's fit fails.
"""

from __future__ import annotations

import concurrent.futures.process
import copy
import json
import os
from pathlib import Path

import pytest
import xarray as xr

from kappamap.phasemap import build_summary, fit_points

DATA = Path(__file__).parent / "data"


def _real_points() -> list[list[dict]]:
    """Profiles of the 4 real points of tests/data, 8 seeds each."""
    points = [[run["profile"] for run in json.loads((DATA / "seed_profiles_n4000.json").read_text())["runs"]]]
    for name in ("seed_profiles_dilation_n4000.json", "seed_profiles_wall_n2000.json"):
        points += [[run["profile"] for run in pt["runs"]] for pt in json.loads((DATA / name).read_text())["points"]]
    return points


def _records() -> list[dict]:
    """6 points: the 4 real ones, one with 3 seeds, one whose seeds all failed; some seeds left out."""
    records = []
    profiles = _real_points()
    layout = [(p, 8) for p in range(len(profiles))] + [(0, 3), (1, 2)]
    for i, (p, n_seeds) in enumerate(layout):
        for s in range(n_seeds):
            records.append({
                "parameters": {"n_atoms": 4000, "k_n": 1000.0 * (1 + i), "phi": 0.65, "drag_ratio": 0.0035,
                               "seed": s + 1},
                "inflation": {"inflation_percent": 10.0, "contacts_changed": 3.0 + s},
                "pack": {"pressure_wall": 0.5 + 0.1 * s, "contact_number": 6.5, "jammed": True},
                "fit": {"response": "anomalous" if s == 0 else "quasi-elastic"},
                # one seed of the first point did not converge; every seed of the last point failed
                "converged": not ((i == 0 and s == 7) or i == len(layout) - 1),
                "profile": copy.deepcopy(profiles[p][s]),
                "run_dir": f"/nonexistent/run{i}-{s}",  # no profile.nc: the records' own covariances
            })
    return records


@pytest.mark.parametrize("options", [{}, {"delta_bic_anomalous": -1e9}, {"radii": "floating"}],
                         ids=["default", "all-anomalous", "floating-radii"])
def test_parallel_summary_is_the_serial_one(options):
    """Same numbers, classes, notes and crossovers with 2 workers as in one process.

    The all-anomalous rule makes every point refit each seed left out and take the
    jackknife interval; floating radii read each seed's inflation (the imposed displacement).
    """
    records = _records()
    serial = build_summary(records, fit_options=options)
    parallel = build_summary(records, fit_options=options, workers=2)
    xr.testing.assert_identical(parallel, serial)
    assert int((serial["n_seeds"] > 0).sum()) == 6
    if options.get("delta_bic_anomalous") == -1e9:  # the leave-one-out refits ran at every fitted point
        assert int((serial["kappa_interval_method"] == "jackknife over seeds").sum()) == 5


def test_points_keep_their_order_across_chunks():
    """More points than chunks of one: every fit comes back to its own point."""
    points = _real_points()
    members = [[{"profile": p, "parameters": {"seed": s}} for s, p in enumerate(points[i % 4][: 2 + i % 7])]
               for i in range(40)]
    serial = fit_points(members)
    parallel = fit_points(members, workers=2)
    assert [f["n_seeds"] for f in parallel] == [2 + i % 7 for i in range(40)]
    assert json.dumps(parallel) == json.dumps(serial)


def test_a_failing_fit_fails_the_same_way_in_a_worker():
    """A broken profile raises the serial path's error with 2 workers (no hang, no point dropped)."""
    records = _records()
    broken = next(r for r in records if r["parameters"]["k_n"] == 3000.0 and r["parameters"]["seed"] == 4)
    broken["profile"]["d_r"] = broken["profile"]["d_r"][:-3]  # shells of unequal lengths
    with pytest.raises(Exception) as serial:
        build_summary(records)
    with pytest.raises(Exception) as parallel:
        build_summary(records, workers=2)
    assert type(parallel.value) is type(serial.value)
    assert str(parallel.value) == str(serial.value)


def test_a_worker_that_dies_fails_the_call(monkeypatch):
    """A worker killed in the middle of a fit (here: it exits) raises at once instead of hanging."""
    import kappamap.phasemap as phasemap

    def die(*args, **kwargs):
        os._exit(3)

    monkeypatch.setattr(phasemap, "fit_point", die)  # the forked workers inherit the patch
    members = [[{"profile": p, "parameters": {"seed": s}} for s, p in enumerate(_real_points()[0][:3])]] * 4
    with pytest.raises(concurrent.futures.process.BrokenProcessPool):
        fit_points(members, workers=2)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_workers_must_be_a_whole_number(workers):
    with pytest.raises(ValueError, match="workers"):
        build_summary(_records(), workers=workers)


def test_notes_and_reasons_name_seeds_by_their_number():
    """A seed the joint fit leaves out is named by its seed number in the point's notes, not by its place."""
    from kappamap.phasemap import fit_point

    members = [{"parameters": {"seed": 11 + s}, "profile": copy.deepcopy(p)}
               for s, p in enumerate(_real_points()[0])]
    members[2]["profile"]["count"] = [0] * len(members[2]["profile"]["count"])  # no usable shell left
    fit = fit_point(members)
    assert fit["n_seeds_used"] == 7 and "seed 13:" in fit["notes"] and "seed 2:" not in fit["notes"]


def test_records_read_from_json_hold_arrays_and_give_the_same_summary(tmp_path):
    """read_records turns the profile's lists into float arrays (null -> NaN, ragged lists left as
    read); the summary of the records read back is the summary of the records as written."""
    import numpy as np

    from kappamap.phasemap import read_records

    records = _records()
    records[0]["profile"]["d_r"][-1] = None  # a shell without a mean, as json writes NaN
    records[1]["profile"]["ragged"] = [[1.0], [1.0, 2.0]]
    paths = []
    for i, record in enumerate(records):
        paths.append(tmp_path / f"{i}" / "result.json")
        paths[-1].parent.mkdir()
        paths[-1].write_text(json.dumps({k: v for k, v in record.items() if k != "run_dir"}))
    read = read_records(paths)
    assert [r["run_dir"] for r in read] == [str(p.parent) for p in paths]
    profile = read[0]["profile"]
    n = len(profile["r"])
    assert all(isinstance(profile[k], np.ndarray) and profile[k].dtype == float and profile[k].shape == (n,)
               for k in ("r", "r_mean", "r_std", "d_r", "d_r_sem", "count"))
    assert profile["d_r_cov"].shape == (n, n) and np.isnan(profile["d_r"][-1])
    assert read[1]["profile"]["ragged"] == [[1.0], [1.0, 2.0]]
    for record, path in zip(records, paths):  # run_dir: the directory a record was read from
        record["run_dir"] = str(path.parent)
    records[0]["profile"]["d_r"][-1] = float("nan")
    xr.testing.assert_identical(build_summary(read), build_summary(records))
