"""`kappamap profile` / `kappamap fit` console script, and the run figure."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from kappamap.dump import write_dump
from kappamap.fit import fit_dataset
from kappamap.models import d0_from_amplitude, screened_model
from kappamap.plots import plot_run
from kappamap.profile import read_profile

KAPPAMAP = Path(sys.executable).with_name("kappamap")
R_OUT = 12.0
KAPPA2 = 0.25  # kappa = 0.5, kappa r_out = 6
R_IN = 0.65


@pytest.fixture(scope="module")
def dumps(tmp_path_factory):
    """N = 4000 random points in a sphere, screened radial field + per-particle noise."""
    tmp = tmp_path_factory.mktemp("cli")
    rng = np.random.default_rng(42)
    n = 4000
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = 1.15 + (R_OUT - 0.5 - 1.15) * rng.random(n) ** (1 / 3)
    pos = u * r[:, None]
    pos[0] = 0.0
    amp = 0.04 / d0_from_amplitude(1.0, KAPPA2, R_IN, R_OUT)
    disp = u * screened_model(r, amp, KAPPA2, R_OUT)[:, None]
    disp += 2e-4 * rng.standard_normal((n, 3))
    disp[0] = 0.0
    radius = np.where(rng.random(n) < 0.5, 0.5, 0.7)
    radius[0] = 0.5
    ids = pd.Index(np.arange(1, n + 1), name="id")

    def frame(p, rad):
        return pd.DataFrame({"type": 1, "radius": rad, "mass": 1.0, "x": p[:, 0], "y": p[:, 1],
                             "z": p[:, 2], "vx": 0.0, "vy": 0.0, "vz": 0.0}, index=ids)

    rad_after = radius.copy()
    rad_after[0] = R_IN
    box = np.array([[-13, 13]] * 3, dtype=float)
    b, a = tmp / "before.dump", tmp / "after.dump"
    write_dump(b, frame(pos, radius).sample(frac=1.0, random_state=1), box, 0)
    write_dump(a, frame(pos + disp, rad_after).sample(frac=1.0, random_state=2), box, 10)
    return tmp, b, a


def run(*args):
    return subprocess.run([str(KAPPAMAP), *map(str, args)], capture_output=True, text=True,
                          check=True)


def test_profile_and_fit_cli(dumps):
    tmp, before, after = dumps
    nc = tmp / "profile.nc"
    run("profile", before, after, "--out", nc, "--r-out", R_OUT, "--shell-width", 1.0)
    ds = read_profile(nc)
    for v in ("d_r", "d_r_sem", "count", "r_mean", "r_std"):
        assert v in ds and ds[v].dims == ("r",)
        assert ds[v].attrs["units"] in ("lj length", "dimensionless")
        assert ds[v].attrs["long_name"]
    assert ds["d_r"].attrs["units"] == "lj length"
    assert ds["count"].attrs["units"] == "dimensionless"
    assert ds.attrs["r_out"] == R_OUT and ds.attrs["r_in"] == R_IN
    assert ds.attrs["shell_width"] == 1.0 and ds.attrs["r_out_estimated"] == 0
    assert int(ds["count"].sum()) + ds.attrs["n_wall_excluded"] == 3999  # the wall layer is left out
    for c in ("centre_x", "centre_y", "centre_z"):
        assert ds.attrs[c] == 0.0

    out = run("fit", nc, "--json", "--out", tmp / "fit.json").stdout
    d = json.loads(out)
    assert json.loads((tmp / "fit.json").read_text()) == d
    for k in ("kappa2", "kappa", "kappa_err", "amplitude", "d0", "d0_classical",
              "chi2_classical", "chi2_screened", "bic_classical", "bic_screened", "delta_bic",
              "response", "reason", "n_shells", "r_min_fit", "r_max_fit"):
        assert k in d, k
    assert d["response"] == "anomalous"
    assert abs(d["kappa"] - 0.5) <= 3 * d["kappa_err"]
    assert abs(d["d0"] - 0.04) <= 3 * d["d0_err"] + 2e-3
    assert d["delta_bic"] == pytest.approx(d["bic_classical"] - d["bic_screened"])

    table = run("fit", nc, "--min-count", 5, "--r-min", 2.0).stdout
    assert "kappa " in table and "1/lj length" in table and "dimensionless" in table
    assert "anomalous" in table


def test_cli_estimates_r_out_and_null_json(dumps, tmp_path):
    _, before, after = dumps
    nc = tmp_path / "p.nc"
    run("profile", before, after, "--out", nc)
    ds = read_profile(nc)
    assert ds.attrs["r_out_estimated"] == 1
    assert R_OUT - 1.0 < ds.attrs["r_out"] <= R_OUT + 0.5
    # a fit range with too few shells: undetermined, NaN fields as JSON null
    d = json.loads(run("fit", nc, "--json", "--r-min", 5.0, "--r-max", 6.0).stdout)
    assert d["response"] == "undetermined" and d["reason"]
    assert d["kappa"] is None


def test_cli_help_lists_subcommands():
    out = subprocess.run([str(KAPPAMAP), "--help"], capture_output=True, text=True,
                         check=True).stdout
    assert "profile" in out and "fit" in out


def test_plot_run(dumps, tmp_path):
    tmp, before, after = dumps
    nc = tmp / "profile_plot.nc"
    run("profile", before, after, "--out", nc, "--r-out", R_OUT)
    ds = read_profile(nc)
    res = fit_dataset(ds)
    fig = plot_run(ds, res, None, "test run")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "r [lj length]" and ax.get_ylabel() == "d_r [lj length]"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "classical" in labels and "screened" in labels
    texts = [t.get_text() for a in fig.axes for t in a.texts]
    assert any("κ =" in s and "interval" in s and "ΔBIC" in s for s in texts)
    assert any(a.get_ylabel() == "d_r [lj length]" for a in fig.axes[5:])  # colorbar
    png = tmp_path / "run.png"
    fig.savefig(png)
    assert png.stat().st_size > 10_000
    # also from the JSON dict form
    fig2 = plot_run(ds, json.loads(json.dumps(res.to_dict())), None, "dict")
    assert len(fig2.axes[0].lines) >= 2
    import matplotlib.pyplot as plt  # no figure leaked into pyplot's state

    assert plt.get_fignums() == []
