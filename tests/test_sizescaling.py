"""Size scaling (kappamap.sizescaling): the kappa_inf fit against closed forms and synthetic
summaries with a known kappa_inf, the dataset it writes and the console script."""

import numpy as np
import pytest
import xarray as xr

from kappamap.cli import main
from kappamap.sizescaling import CURVE_DIMS, fit_kappa_inf, fit_line, signed_kappa, size_scaling

SIZES = np.array([2000, 5000, 10000, 20000])


def r_out_of(n_atoms, phi):
    """Wall radius [lj length] of N spheres (radii 0.5 and 0.7, half each) at packing fraction phi."""
    volume = n_atoms * (4 / 3) * np.pi * (0.5**3 + 0.7**3) / 2 / phi
    return (3 * volume / (4 * np.pi)) ** (1 / 3)


def synthetic_summary(kappa_of_r, half_width, delta_bic_of_n, rng=None):
    """A summary on the real dimensions: two cases (soft, stiff) x 2 inflations, NaN off the cases.

    ``kappa_of_r(r_out, case)`` gives the true signed kappa [1/lj length]; the stated
    interval is kappa +- half_width; with ``rng`` the fitted kappa scatters by half_width.
    """
    coords = {"n_atoms": SIZES, "k_n": [2000.0, 200000.0], "phi": [0.647, 0.70], "drag_ratio": [0.0035],
              "inflation": [10.0, 30.0]}
    shape = tuple(len(v) for v in coords.values())
    dims = tuple(coords)
    data = {name: np.full(shape, np.nan) for name in
            ("kappa2", "kappa2_lo", "kappa2_hi", "delta_bic", "r_out", "pressure_over_k_n", "n_seeds", "response")}
    for case, (ik, ip) in enumerate(((0, 0), (1, 1))):
        for ii in range(2):
            for i, n in enumerate(SIZES):
                r = r_out_of(n, coords["phi"][ip])
                s = kappa_of_r(r, case) + (rng.normal(0, half_width) if rng is not None else 0.0)
                idx = (i, ik, ip, 0, ii)
                data["kappa2"][idx] = s * abs(s)
                data["kappa2_lo"][idx] = (s - half_width) * abs(s - half_width)
                data["kappa2_hi"][idx] = (s + half_width) * abs(s + half_width)
                data["delta_bic"][idx] = delta_bic_of_n(n)
                data["r_out"][idx] = r
                data["pressure_over_k_n"][idx] = 1e-3
                data["n_seeds"][idx] = 4
                data["response"][idx] = 0
    return xr.Dataset({k: (dims, v) for k, v in data.items()}, coords=coords)


def test_signed_kappa_is_monotone_and_keeps_the_sign():
    k2 = np.array([-4.0, -0.25, 0.0, 0.25, 4.0])
    np.testing.assert_allclose(signed_kappa(k2), [-2.0, -0.5, 0.0, 0.5, 2.0])


def test_line_fit_matches_the_closed_form():
    rng = np.random.default_rng(1)
    x = np.array([0.02, 0.05, 0.07, 0.1, 0.13])
    sigma = rng.uniform(0.02, 0.1, x.size)
    y = 0.3 - 2.0 * x + rng.normal(0, sigma)
    w = 1 / sigma**2
    s, sx, sxx, sy, sxy = w.sum(), (w * x).sum(), (w * x * x).sum(), (w * y).sum(), (w * x * y).sum()
    delta = s * sxx - sx**2
    a, b = (sxx * sy - sx * sxy) / delta, (s * sxy - sx * sy) / delta
    chi2 = (w * (y - a - b * x) ** 2).sum()
    scale = max(1.0, np.sqrt(chi2 / 3))
    fit = fit_line(x, y, sigma)
    assert fit.intercept == pytest.approx(a, rel=1e-12)
    assert fit.slope == pytest.approx(b, rel=1e-12)
    assert fit.chi2 == pytest.approx(chi2, rel=1e-10)
    assert fit.intercept_err == pytest.approx(np.sqrt(sxx / delta) * scale, rel=1e-10)
    assert fit.slope_err == pytest.approx(np.sqrt(s / delta) * scale, rel=1e-10)
    from scipy import stats
    q = stats.t.ppf(0.84, 3)
    assert fit.intercept_hi - fit.intercept == pytest.approx(q * fit.intercept_err, rel=1e-12)


def test_too_few_points_give_nan_and_a_reason():
    fit = fit_line([0.1, 0.2, np.nan], [1.0, 2.0, 3.0], [0.1, 0.1, 0.1])
    assert np.isnan(fit.intercept) and "2 usable points" in fit.reason


def test_exact_screening_recovers_kappa_inf():
    kappa_inf, c = 0.6, -4.0
    fit = fit_kappa_inf(r_out_of(SIZES, 0.647), kappa_inf + c / r_out_of(SIZES, 0.647),
                        kappa_inf + c / r_out_of(SIZES, 0.647) - 0.05,
                        kappa_inf + c / r_out_of(SIZES, 0.647) + 0.05)
    assert fit.intercept == pytest.approx(kappa_inf, abs=1e-10)
    assert fit.slope == pytest.approx(c, abs=1e-8)
    assert fit.error_scale == 1.0  # chi2 = 0: the stated errors are kept


@pytest.mark.parametrize("true_sigma, low, high", [(0.04, 0.68, 0.90), (0.08, 0.65, 0.80)])
def test_kappa_inf_interval_covers_the_truth_at_its_level(true_sigma, low, high):
    """Known kappa_inf, kappa scattered by true_sigma, stated errors 0.04: the 68 % interval
    covers the truth at least at its level when the errors are right (the Student t and
    max(1, sqrt(chi2/dof)) can only widen it), and still near it when they are stated 2x
    too small, as the joint fit's kappa intervals are (plain stated errors would give 49 %)."""
    rng = np.random.default_rng(7)
    r = r_out_of(SIZES, 0.647)
    covered, trials = 0, 2000
    for _ in range(trials):
        kappa = 0.5 + 3.0 / r + rng.normal(0, true_sigma, r.size)
        fit = fit_kappa_inf(r, kappa, kappa - 0.04, kappa + 0.04)
        covered += fit.intercept_lo <= 0.5 <= fit.intercept_hi
    assert low <= covered / trials <= high


@pytest.mark.parametrize("true_sigma", [0.04, 0.08])
def test_kappa_inf_95_percent_interval_covers_at_its_level(true_sigma):
    """The same synthetic curves on the five sizes of the size study (2000 to 42876): the 95 %
    interval (docs/size-scaling.md quotes it beside the 68 % one) covers the truth at least at
    its level, whether the errors are right or stated 2x too small (at 68 % the same curves
    give 0.82 and 0.71)."""
    rng = np.random.default_rng(7)
    r = r_out_of(np.array([2000, 5000, 10000, 20000, 42876]), 0.647)
    covered, trials = 0, 2000
    for _ in range(trials):
        kappa = 0.5 + 3.0 / r + rng.normal(0, true_sigma, r.size)
        fit = fit_kappa_inf(r, kappa, kappa - 0.04, kappa + 0.04, level=0.95)
        assert fit.level == 0.95
        covered += fit.intercept_lo <= 0.5 <= fit.intercept_hi
    assert covered / trials >= 0.94


def test_size_scaling_separates_screening_from_a_size_set_anomaly():
    """Case 0 screens with kappa_inf = 0.7; case 1 has kappa r_out = 6 at every N (kappa_inf = 0)."""
    truth = {0: lambda r: 0.7 - 5.0 / r, 1: lambda r: 6.0 / r}
    ds = size_scaling(synthetic_summary(lambda r, case: truth[case](r), 0.03, lambda n: 2.0 * np.log(n) - 10))
    soft = ds.sel(k_n=2000.0, phi=0.647, drag_ratio=0.0035, inflation=30.0)
    stiff = ds.sel(k_n=200000.0, phi=0.70, drag_ratio=0.0035, inflation=10.0)
    assert float(soft.kappa_inf) == pytest.approx(0.7, abs=1e-9)
    assert float(stiff.kappa_inf) == pytest.approx(0.0, abs=1e-9)
    assert float(stiff.finite_size_c) == pytest.approx(6.0, abs=1e-7)
    np.testing.assert_allclose(stiff.kappa_r_out.values, 6.0, rtol=1e-9)
    assert float(soft.delta_bic_slope) == pytest.approx(2.0, abs=1e-9)
    assert int(soft.n_sizes) == 4 and str(soft.fit_reason.values) == ""
    # the off-case combinations have no fit at all
    off = ds.sel(k_n=2000.0, phi=0.70, drag_ratio=0.0035, inflation=10.0)
    assert np.isnan(off.kappa).all() and int(off.response.max()) == -1
    assert ds.kappa_inf.attrs["units"] == "1 / lj length"
    assert ds.kappa_r_out.attrs["units"] == "dimensionless"


def test_noisy_synthetic_summary_gives_an_interval_around_the_truth():
    rng = np.random.default_rng(3)
    ds = size_scaling(synthetic_summary(lambda r, case: 0.5 + 2.0 / r, 0.02, lambda n: 5.0, rng=rng))
    c = ds.sel(k_n=2000.0, phi=0.647, drag_ratio=0.0035, inflation=10.0)
    assert float(c.kappa_inf_lo) < float(c.kappa_inf) < float(c.kappa_inf_hi)
    assert abs(float(c.kappa_inf) - 0.5) < 4 * float(c.kappa_inf_err)
    assert float(c.kappa_fit_dof) == 2
    # delta_bic constant in N: zero slope, no spread
    assert float(c.delta_bic_slope) == pytest.approx(0.0, abs=1e-9)
    # the 95 % interval beside the 68 % one: the same fit at that level, and wider
    wide = fit_kappa_inf(c.r_out.values, c.kappa.values, c.kappa_lo.values, c.kappa_hi.values, level=0.95)
    assert float(c.kappa_inf_lo_95) == pytest.approx(wide.intercept_lo, rel=1e-12)
    assert float(c.kappa_inf_hi_95) == pytest.approx(wide.intercept_hi, rel=1e-12)
    assert float(c.kappa_inf_lo_95) < float(c.kappa_inf_lo) and float(c.kappa_inf_hi) < float(c.kappa_inf_hi_95)
    assert ds.kappa_inf_hi_95.attrs["confidence_level"] == 0.95 and ds.kappa_inf_hi.attrs["confidence_level"] == 0.68
    assert ds.kappa_inf_hi_95.attrs["units"] == "1 / lj length"
    assert float(c.delta_bic_slope_lo_95) == pytest.approx(0.0, abs=1e-9)


def test_two_sizes_are_not_extrapolated():
    summary = synthetic_summary(lambda r, case: 0.5, 0.02, lambda n: 1.0).isel(n_atoms=[0, 1])
    ds = size_scaling(summary)
    c = ds.sel(k_n=2000.0, phi=0.647, drag_ratio=0.0035, inflation=10.0)
    assert np.isnan(float(c.kappa_inf)) and "fewer than 3" in str(c.fit_reason.values)
    assert np.isnan(float(c.kappa_inf_lo_95)) and np.isnan(float(c.kappa_inf_hi_95))


def test_a_summary_without_kappa2_intervals_is_refused_by_name():
    summary = synthetic_summary(lambda r, case: 0.5, 0.02, lambda n: 1.0).drop_vars(["kappa2_lo"])
    with pytest.raises(ValueError, match="kappa2_lo"):
        size_scaling(summary)
    with pytest.raises(ValueError, match="n_atoms"):
        size_scaling(synthetic_summary(lambda r, case: 0.5, 0.02, lambda n: 1.0).isel(n_atoms=0))


def test_console_script_writes_netcdf_and_figure(tmp_path, capsys):
    path = tmp_path / "phase_map_summary.nc"
    synthetic_summary(lambda r, case: 0.7 - 5.0 / r, 0.03, lambda n: np.log(n)).to_netcdf(path)
    out = tmp_path / "size_scaling.nc"
    assert main(["size-scaling", str(path), "--out", str(out), "--figure", str(tmp_path / "size_scaling")]) == 0
    assert (tmp_path / "size_scaling.png").stat().st_size > 0 and (tmp_path / "size_scaling.pdf").exists()
    with xr.open_dataset(out) as ds:
        assert set(CURVE_DIMS) | {"n_atoms"} <= set(ds.dims)
        # the synthetic summary's coordinates have no attributes: the size scaling labels its own
        assert ds.k_n.attrs["units"] == "lj pressure" and ds.inflation.attrs["units"] == "percent"
        assert ds.n_atoms.attrs["units"] == "dimensionless"
        assert float(ds.kappa_inf.sel(k_n=2000.0, phi=0.647, drag_ratio=0.0035, inflation=10.0)) == \
            pytest.approx(0.7, abs=1e-9)
    assert "kappa_inf = 0.7" in capsys.readouterr().out


def test_console_script_names_a_bad_summary(tmp_path, capsys):
    path = tmp_path / "old_summary.nc"
    synthetic_summary(lambda r, case: 0.5, 0.02, lambda n: 1.0).drop_vars(["kappa2_hi"]).to_netcdf(path)
    assert main(["size-scaling", str(path), "--out", str(tmp_path / "s.nc")]) == 2
    err = capsys.readouterr().err
    assert "old_summary.nc" in err and "kappa2_hi" in err
    assert not (tmp_path / "s.nc").exists()


def pressure_summary(kappa_inf, c, phis):
    """A soft curve whose phi changes with N (one phi per size), exact kappa = kappa_inf + c / r_out."""
    coords = {"n_atoms": SIZES, "k_n": [2000.0], "phi": sorted(set(phis)), "drag_ratio": [0.0035],
              "inflation": [30.0]}
    shape = tuple(len(v) for v in coords.values())
    data = {name: np.full(shape, np.nan) for name in
            ("kappa2", "kappa2_lo", "kappa2_hi", "delta_bic", "r_out", "pressure_over_k_n", "n_seeds", "response")}
    for i, (n, phi) in enumerate(zip(SIZES, phis)):
        r = r_out_of(n, phi)
        s = kappa_inf + c / r
        idx = (i, 0, coords["phi"].index(phi), 0, 0)
        data["kappa2"][idx], data["kappa2_lo"][idx], data["kappa2_hi"][idx] = s * s, (s - 0.05) ** 2, (s + 0.05) ** 2
        data["delta_bic"][idx], data["r_out"][idx], data["pressure_over_k_n"][idx] = 20.0, r, 2e-4
        data["n_seeds"][idx], data["response"][idx] = 4, 1
    return xr.Dataset({k: (tuple(coords), v) for k, v in data.items()}, coords=coords)


def test_fixed_pressure_curves_join_the_phi_of_every_size():
    """phi grows with N along the curve: fixed-phi curves have one size each (no fit); the fixed-pressure
    curve has all four, recovers kappa_inf exactly and keeps each size's phi."""
    phis = [0.626, 0.634, 0.639, 0.644]
    summary = pressure_summary(0.4, 3.0, phis)
    per_phi = size_scaling(summary)
    assert np.all(per_phi["n_sizes"].fillna(0).values <= 1)
    assert np.all(np.isnan(per_phi["kappa_inf"].values))
    joined = size_scaling(summary, curves="fixed-pressure")
    assert "phi" not in joined.dims and joined.attrs["curves"] == "fixed-pressure"
    point = joined.squeeze()
    assert int(point.n_sizes) == 4
    assert float(point.kappa_inf) == pytest.approx(0.4, abs=1e-9)
    assert float(point.finite_size_c) == pytest.approx(3.0, rel=1e-9)
    np.testing.assert_allclose(point["phi"].values, phis)
    assert point["phi"].attrs["units"] == "dimensionless"


def test_fixed_pressure_refuses_two_phis_at_one_size():
    summary = pressure_summary(0.4, 3.0, [0.626, 0.634, 0.639, 0.644])
    # give N = 5000 a second fitted phi
    extra = summary.sel(n_atoms=5000, phi=0.634)
    for name in ("kappa2", "kappa2_lo", "kappa2_hi", "delta_bic", "r_out", "pressure_over_k_n", "n_seeds", "response"):
        summary[name].loc[{"n_atoms": 5000, "phi": 0.639}] = extra[name]
    with pytest.raises(ValueError, match="one phi per size.*n_atoms.*5000.*0.634, 0.639"):
        size_scaling(summary, curves="fixed-pressure")
    with pytest.raises(ValueError, match="curves must be one of"):
        size_scaling(summary, curves="fixed-N")


def test_console_script_size_scaling_fixed_pressure(tmp_path, capsys):
    path = tmp_path / "summary.nc"
    pressure_summary(0.4, 3.0, [0.626, 0.634, 0.639, 0.644]).to_netcdf(path)
    out = tmp_path / "scaling.nc"
    assert main(["size-scaling", str(path), "--out", str(out), "--curves", "fixed-pressure",
                 "--figure", str(tmp_path / "fig")]) == 0
    assert "fixed P/k_n" in capsys.readouterr().out
    assert (tmp_path / "fig.png").stat().st_size > 0
    with xr.open_dataset(out) as ds:
        assert float(ds.kappa_inf.squeeze()) == pytest.approx(0.4, abs=1e-9)


def test_the_sweep_check_of_fixed_pressure_curves_names_the_size_with_two_phis():
    """kappamap.sizescaling.phis_per_size_conflict on real run tables (kappamap.sweep.run_table):
    one phi per size of a curve passes; a second phi at one size is named, with its curve."""
    import pandas as pd

    from kappamap.sizescaling import phis_per_size_conflict
    from kappamap.sweep import run_table

    sweep = {"n_atoms": [2000], "k_n": [2000.0, 200000.0], "phi": [0.626], "inflation": [10.0, 30.0],
             "drag_ratio": [0.0035], "seeds": [1, 2], "n_seeds": 0}
    extra = pd.DataFrame([{"n_atoms": n, "k_n": 2000.0, "phi": phi, "drag_ratio": 0.0035, "seed": 1,
                           "inflation": 10.0} for n, phi in ((5000, 0.634), (10000, 0.639))])
    assert phis_per_size_conflict(run_table(sweep, extra)) == ""
    # a second phi at N = 5000 on the k_n = 2000, +10 % curve only
    second = pd.concat([extra, extra.iloc[[0]].assign(phi=0.64)], ignore_index=True)
    message = phis_per_size_conflict(run_table(sweep, second))
    assert "n_atoms = 5000, k_n = 2000, drag_ratio = 0.0035, inflation = 10 has phi = 0.634, 0.64" in message
    assert "1 (size, curve) pair(s)" in message
    # a grid of two phis at every size: every (size, curve) pair is counted
    grid = run_table({**sweep, "n_atoms": [500, 600], "phi": [0.64, 0.65]})
    assert "8 (size, curve) pair(s)" in phis_per_size_conflict(grid)
