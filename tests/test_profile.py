"""Displacement profile (kappamap.profile) on small systems written as real dump files."""

import math

import numpy as np
import pandas as pd
import pytest

from kappamap.dump import read_dump, write_dump
from kappamap.profile import (
    estimate_r_out,
    profile_dataset,
    radial_displacement,
    read_profile,
    shell_average,
    write_profile,
    z_slab,
)

CENTRE = np.array([0.3, -0.2, 0.15])
R_BOX = 6.0


def make_pair(tmp_path, n=400, seed=0, r_in_before=0.5, r_in_after=0.65):
    """Random particles in a sphere around CENTRE, displaced by a known field.

    Rows are shuffled differently in the two dumps; returns paths and the truth.
    """
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    rad = R_BOX * rng.random(n) ** (1 / 3)
    rad = np.clip(rad, 0.3, None)
    pos = CENTRE + u * rad[:, None]
    pos[0] = CENTRE  # id 1: the centre sphere
    radius = np.where(rng.random(n) < 0.5, 0.5, 0.7)
    radius[0] = r_in_before
    g = 0.02 * (R_BOX**3 / rad**2 - rad) / (R_BOX**3)  # radial part of the field
    disp = u * g[:, None] + 1e-3 * rng.standard_normal((n, 3))  # plus non-radial noise
    disp[0] = 0.0
    ids = np.arange(1, n + 1)

    def frame(p, rads, order):
        df = pd.DataFrame({"id": ids, "type": np.where(rads > 0.6, 2, 1), "radius": rads,
                           "mass": 1.0, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                           "vx": 0.0, "vy": 0.0, "vz": 0.0})
        return df.iloc[order].set_index("id")

    rad_after = radius.copy()
    rad_after[0] = r_in_after
    box = np.array([[-8, 8]] * 3, dtype=float)
    before, after = tmp_path / "before.dump", tmp_path / "after.dump"
    write_dump(before, frame(pos, radius, rng.permutation(n)), box, 0)
    write_dump(after, frame(pos + disp, rad_after, rng.permutation(n)), box, 100)
    return before, after, dict(pos=pos, disp=disp, radius=radius, g=g, rad=rad)


def brute_force(pos, disp, centre, width, r_out):
    """Python-loop shell average over particles 2..n."""
    n_shells = math.ceil(r_out / width)
    vals = [[] for _ in range(n_shells)]
    rs = [[] for _ in range(n_shells)]
    for i in range(1, len(pos)):
        rel = pos[i] - centre
        r = math.sqrt(sum(c * c for c in rel))
        dr = sum(disp[i][k] * rel[k] for k in range(3)) / r
        k = int(r // width)
        if k < n_shells:
            vals[k].append(dr)
            rs[k].append(r)
    mean, sem, cnt, rmean = [], [], [], []
    for v, rr in zip(vals, rs):
        cnt.append(len(v))
        mean.append(sum(v) / len(v) if v else math.nan)
        rmean.append(sum(rr) / len(rr) if rr else math.nan)
        if len(v) >= 2:
            m = sum(v) / len(v)
            var = sum((x - m) ** 2 for x in v) / (len(v) - 1)
            sem.append(math.sqrt(var / len(v)))
        else:
            sem.append(math.nan)
    return np.array(mean), np.array(sem), np.array(cnt), np.array(rmean)


@pytest.mark.parametrize("width", [1.0, 0.7])
def test_shell_average_equals_brute_force(tmp_path, width):
    before, after, t = make_pair(tmp_path, seed=1)
    ds = profile_dataset(before, after, shell_width=width, r_out=R_BOX, wall_exclusion=0.0)
    mean, sem, cnt, rmean = brute_force(t["pos"], t["disp"], CENTRE, width, R_BOX)
    np.testing.assert_array_equal(ds["count"].to_numpy(), cnt)
    np.testing.assert_allclose(ds["d_r"].to_numpy(), mean, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(ds["d_r_sem_independent"].to_numpy(), sem, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(ds["r_mean"].to_numpy(), rmean, rtol=1e-12)
    assert ds["count"].sum() == len(t["pos"]) - 1  # centre excluded, all inside r_out
    np.testing.assert_allclose(ds["r"].to_numpy(), width * (np.arange(len(cnt)) + 0.5))


def test_pure_radial_field_is_recovered(tmp_path):
    rng = np.random.default_rng(2)
    n = 300
    pos = CENTRE + rng.uniform(-4, 4, (n, 3))
    pos[0] = CENTRE
    rel = pos - CENTRE
    r = np.linalg.norm(rel, axis=1)
    r[0] = 1.0
    g = 0.01 / r**2
    disp = rel / r[:, None] * g[:, None]
    disp[0] = 0.0
    idx = pd.Index(np.arange(1, n + 1), name="id")
    cols = lambda p: pd.DataFrame({"radius": 0.5, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2]},  # noqa: E731
                                  index=idx)
    write_dump(tmp_path / "b.dump", cols(pos), np.array([[-9, 9]] * 3), 0)
    write_dump(tmp_path / "a.dump", cols(pos + disp), np.array([[-9, 9]] * 3), 1)
    rd = radial_displacement(tmp_path / "b.dump", tmp_path / "a.dump")
    np.testing.assert_allclose(rd.d_r, g[1:], rtol=1e-9)
    np.testing.assert_allclose(rd.r, r[1:], rtol=1e-14)
    np.testing.assert_array_equal(rd.ids, np.arange(2, n + 1))


def test_attributes_units_and_netcdf_roundtrip(tmp_path):
    before, after, t = make_pair(tmp_path, seed=3, r_in_before=0.5, r_in_after=0.65)
    ds = profile_dataset(before, after, r_out=R_BOX)
    assert ds.attrs["r_in"] == 0.65 and ds.attrs["r_in_before"] == 0.5
    assert ds.attrs["r_out"] == R_BOX and ds.attrs["r_out_estimated"] == 0
    assert ds.attrs["shell_width"] == 1.0
    assert (ds.attrs["centre_x"], ds.attrs["centre_y"], ds.attrs["centre_z"]) == tuple(CENTRE)
    for v in ("d_r", "d_r_sem", "r_mean", "r_std"):
        assert ds[v].attrs["units"] == "lj length" and ds[v].attrs["long_name"]
    assert ds["count"].attrs["units"] == "dimensionless"
    assert ds["r"].attrs["units"] == "lj length"
    path = tmp_path / "p.nc"
    write_profile(ds, path)
    back = read_profile(path)
    for v in ("d_r", "d_r_sem", "count", "r_mean", "slab_x", "slab_d_r"):
        np.testing.assert_array_equal(back[v].to_numpy(), ds[v].to_numpy())
        assert back[v].attrs == ds[v].attrs
    assert back.attrs["r_in"] == 0.65 and back.attrs["r_out"] == R_BOX


def test_r_out_estimated(tmp_path):
    before, after, t = make_pair(tmp_path, seed=4)
    ds = profile_dataset(before, after)
    expect = np.max(np.linalg.norm(t["pos"] - CENTRE, axis=1) + t["radius"])
    assert ds.attrs["r_out"] == pytest.approx(expect, rel=1e-14)
    assert ds.attrs["r_out_estimated"] == 1 and "estimated" in ds.attrs["r_out_source"]
    assert estimate_r_out(read_dump(before), CENTRE) == pytest.approx(expect, rel=1e-14)


def test_slab(tmp_path):
    before, after, t = make_pair(tmp_path, seed=5)
    sl = z_slab(before, after, half_width=0.5)
    rel = t["pos"][1:] - CENTRE
    sel = np.abs(rel[:, 2]) < 0.5
    order = np.argsort(rel[sel, 0])
    np.testing.assert_allclose(np.sort(sl.x), rel[sel, 0][order], rtol=1e-12)
    r = np.linalg.norm(rel[sel], axis=1)
    dr = np.einsum("ij,ij->i", t["disp"][1:][sel], rel[sel]) / r
    np.testing.assert_allclose(sl.d_r[np.argsort(sl.x)], dr[order], rtol=1e-8, atol=1e-14)
    ds = profile_dataset(before, after, r_out=R_BOX, slab_half_width=0.5)
    assert ds.sizes["slab"] == np.count_nonzero(sel)


def test_empty_and_single_shells():
    r = np.array([0.2, 2.5, 2.6, 2.7])
    d = np.array([1.0, 2.0, 4.0, 6.0])
    sa = shell_average(r, d, 1.0, 4.0)
    np.testing.assert_array_equal(sa.count, [1, 0, 3, 0])
    assert sa.d_r[0] == 1.0 and math.isnan(sa.d_r_sem[0])  # count 1: no sem
    assert math.isnan(sa.d_r[1]) and math.isnan(sa.d_r_sem[1])
    assert sa.d_r[2] == pytest.approx(4.0)
    assert sa.d_r_sem[2] == pytest.approx(2.0 / math.sqrt(3))
    # a large common displacement does not spoil the variance (two-pass)
    sb = shell_average(r, d + 1e8, 1.0, 4.0)
    assert sb.d_r_sem[2] == pytest.approx(2.0 / math.sqrt(3), rel=1e-6)


def test_mismatched_ids_raise(tmp_path):
    before, after, _ = make_pair(tmp_path, seed=6)
    a = read_dump(after)
    write_dump(tmp_path / "short.dump", a.atoms.iloc[:-1], a.box, 0)
    with pytest.raises(ValueError, match="different atoms"):
        profile_dataset(before, tmp_path / "short.dump", r_out=R_BOX)
    with pytest.raises(ValueError, match="centre atom id"):
        profile_dataset(before, after, r_out=R_BOX, centre_id=10**6)


def test_profile_has_covariance_and_old_profiles_are_refused(tmp_path):
    from kappamap.profile import ProfileFormatError

    before, after, _ = make_pair(tmp_path, seed=4)
    ds = profile_dataset(before, after, r_out=R_BOX)
    cov = ds["d_r_cov"].to_numpy()
    assert ds["d_r_cov"].dims == ("r", "r_")
    np.testing.assert_array_equal(ds["r_"].to_numpy(), ds["r"].to_numpy())
    np.testing.assert_allclose(ds["d_r_sem"].to_numpy(), np.sqrt(np.diag(cov)))
    assert ds.attrs["error_model"] and ds.attrs["wall_exclusion"] == 1.4
    ok = np.isfinite(np.diag(cov))
    assert np.linalg.eigvalsh(cov[np.ix_(ok, ok)]).min() > 0
    old = tmp_path / "old.nc"
    legacy = ds.drop_vars(["d_r_cov", "r_"])
    legacy.attrs.pop("error_model")
    write_profile(legacy, old)
    with pytest.raises(ProfileFormatError, match="kappamap profile"):
        read_profile(old)
    assert "d_r_cov" not in read_profile(old, require_covariance=False)
