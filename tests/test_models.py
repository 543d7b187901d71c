"""Classical and screened radial displacement models (kappamap.models)."""

import numpy as np
import pytest
from scipy.special import jv, spherical_in, spherical_kn, yv

from kappamap.models import (
    Z_SERIES,
    classical_basis,
    classical_from_d0,
    classical_model,
    d0_from_amplitude,
    screened_basis,
    screened_from_d0,
    screened_model,
)

R_OUT = 25.0
R_IN = 0.65


def ode_residual(f, r, kappa2, h=1e-3):
    """Relative residual of f'' + 2f'/r - 2f/r^2 + kappa2 f (4th-order differences)."""
    fm2, fm1, f0, fp1, fp2 = (f(r + k * h) for k in (-2, -1, 0, 1, 2))
    d1 = (-fp2 + 8 * fp1 - 8 * fm1 + fm2) / (12 * h)
    d2 = (-fp2 + 16 * fp1 - 30 * f0 + 16 * fm1 - fm2) / (12 * h * h)
    res = d2 + 2 * d1 / r - 2 * f0 / r**2 + kappa2 * f0
    scale = np.abs(d2) + np.abs(2 * d1 / r) + np.abs(2 * f0 / r**2) + np.abs(kappa2 * f0)
    return np.max(np.abs(res) / np.max(scale))


R_GRID = np.linspace(0.8, 24.0, 60)


def test_classical_solves_ode_and_boundary_conditions():
    assert ode_residual(lambda x: classical_basis(x, R_OUT), R_GRID, 0.0) < 1e-8
    assert classical_basis(R_OUT, R_OUT) == pytest.approx(0.0, abs=1e-12)
    d = classical_from_d0(np.array([R_IN, R_OUT]), 0.04, R_IN, R_OUT)
    assert d[0] == pytest.approx(0.04, rel=1e-14) and d[1] == pytest.approx(0.0, abs=1e-15)
    # the paper form is the normalised basis form
    amp = 0.04 / classical_basis(R_IN, R_OUT)
    np.testing.assert_allclose(classical_from_d0(R_GRID, 0.04, R_IN, R_OUT),
                               classical_model(R_GRID, amp, R_OUT), rtol=1e-13)


@pytest.mark.parametrize("kappa2", [0.0, 1e-6, -1e-6, 0.01, -0.01, 0.09, -0.09, 0.787, -0.787,
                                    4.0, -4.0])
def test_screened_solves_ode(kappa2):
    assert ode_residual(lambda x: screened_basis(x, kappa2, R_OUT), R_GRID, kappa2) < 2e-7


@pytest.mark.parametrize("kappa2", [0.0, 0.3, -0.3, 400.0, -400.0, 1e-16, -1e-16])
def test_screened_boundary_conditions(kappa2):
    b_out = screened_basis(R_OUT, kappa2, R_OUT)
    assert abs(b_out) <= 1e-12 * np.max(np.abs(screened_basis(R_GRID, kappa2, R_OUT)))
    d = screened_from_d0(np.array([R_IN, 10.0, R_OUT]), 0.04, kappa2, R_IN, R_OUT)
    assert d[0] == pytest.approx(0.04, rel=1e-12)
    assert d[2] == pytest.approx(0.0, abs=1e-14)
    amp = 0.04 / screened_basis(R_IN, kappa2, R_OUT)
    assert d0_from_amplitude(amp, kappa2, R_IN, R_OUT) == pytest.approx(0.04, rel=1e-12)
    np.testing.assert_allclose(screened_model(R_GRID, amp, kappa2, R_OUT),
                               screened_from_d0(R_GRID, 0.04, kappa2, R_IN, R_OUT), rtol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_screened_tends_to_classical(sign):
    c = classical_basis(R_GRID, R_OUT)
    devs = []
    for k2 in [1e-3, 1e-4, 1e-5, 1e-6]:
        dev = np.max(np.abs(screened_basis(R_GRID, sign * k2, R_OUT) - c)) / np.max(np.abs(c))
        devs.append(dev)
    # the deviation vanishes like kappa2 (plus |kappa2|^1.5 on the modified branch)
    ratios = np.array(devs[:-1]) / np.array(devs[1:])
    assert np.all(ratios > 3), ratios
    assert 5 < ratios[-1] < 20, ratios
    assert devs[-1] < 1e-4
    for tiny in (1e-16, 1e-20):  # kappa = 1e-8, 1e-10
        np.testing.assert_allclose(screened_basis(R_GRID, sign * tiny, R_OUT), c, rtol=1e-12)
    assert np.array_equal(screened_basis(R_GRID, 0.0, R_OUT), screened_basis(R_GRID, -0.0, R_OUT))


def test_screened_continuous_across_series_switch():
    # points on both sides of |kappa2| (r_out - r)^2 = Z_SERIES, on both branches
    for sign in (1.0, -1.0):
        k2 = sign * 0.5
        r_switch = R_OUT - np.sqrt(Z_SERIES / abs(k2))
        r = r_switch + np.array([-1e-9, 1e-9])
        b = screened_basis(r, k2, R_OUT)
        assert abs(b[1] - b[0]) <= 1e-9 * np.max(np.abs(screened_basis(R_GRID, k2, R_OUT)))


def test_oscillatory_branch_matches_elementary_spherical_bessel():
    """Independent closed form j1 = sin x/x^2 - cos x/x, y1 = -cos x/x^2 - sin x/x."""

    def j1(x):
        return np.sin(x) / x**2 - np.cos(x) / x

    def y1(x):
        return -np.cos(x) / x**2 - np.sin(x) / x

    for kappa in (0.1, 0.669, 0.887, 3.0):
        ref = 3 * kappa * R_OUT**2 * (j1(kappa * R_GRID) * y1(kappa * R_OUT)
                                      - y1(kappa * R_GRID) * j1(kappa * R_OUT))
        b = screened_basis(R_GRID, kappa**2, R_OUT)
        np.testing.assert_allclose(b, ref, rtol=1e-9, atol=1e-10 * np.max(np.abs(ref)))


def test_cylindrical_bessel_would_fail():
    """J1, Y1 (cylindrical) do not solve the equation; the spherical ones do."""
    kappa = 0.887

    def cyl(x):
        return yv(1, kappa * x) * jv(1, kappa * R_OUT) - jv(1, kappa * x) * yv(1, kappa * R_OUT)

    assert ode_residual(cyl, R_GRID, kappa**2) > 1e-2
    assert ode_residual(lambda x: screened_basis(x, kappa**2, R_OUT), R_GRID, kappa**2) < 1e-7
    # and the two d0-normalised profiles differ by a sizeable fraction of d0
    cyl_d = 0.04 * cyl(R_GRID) / cyl(R_IN)
    sph_d = screened_from_d0(R_GRID, 0.04, kappa**2, R_IN, R_OUT)
    assert np.max(np.abs(cyl_d - sph_d)) > 0.004


def test_modified_branch_matches_scipy_spherical_in_kn():
    for q in (0.05, 0.3, 1.0, 5.0):  # q r_out <= 125: unscaled scipy values still finite
        x = q * R_OUT
        w = np.exp(-x) * (1 + x + x * x / 2)
        ref = 6 * q * R_OUT**2 / np.pi * w * (
            spherical_kn(1, q * R_GRID) * spherical_in(1, q * R_OUT)
            - spherical_in(1, q * R_GRID) * spherical_kn(1, q * R_OUT))
        b = screened_basis(R_GRID, -q * q, R_OUT)
        np.testing.assert_allclose(b, ref, rtol=1e-10, atol=1e-300)


@pytest.mark.parametrize("kappa2", [400.0, -400.0, 2500.0, -2500.0, -1e6])
def test_screened_stable_for_large_kappa(kappa2):
    r = np.linspace(R_IN, R_OUT, 400)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        b = screened_basis(r, kappa2, R_OUT)
    assert np.all(np.isfinite(b))
    if kappa2 < 0:  # modified branch: >= 0 (may underflow to 0), decreasing, no overflow
        assert b[0] > 0 and np.all(b >= 0) and np.all(np.diff(b) <= 0)
        d = screened_from_d0(r, 0.04, kappa2, R_IN, R_OUT)
        assert np.all(np.isfinite(d)) and d[0] == pytest.approx(0.04)


def test_screened_broadcasts_grid():
    k2 = np.array([-0.2, 0.0, 0.3])
    tab = screened_basis(R_GRID[None, :], k2[:, None], R_OUT)
    assert tab.shape == (3, len(R_GRID))
    for i, k in enumerate(k2):
        np.testing.assert_array_equal(tab[i], screened_basis(R_GRID, k, R_OUT))


@pytest.mark.parametrize("block", [1, 7, 16384, 10**9])
def test_table_in_row_blocks_is_the_elementwise_basis_bit_for_bit(monkeypatch, block):
    """The table path (closed forms in blocks of rows, the series elements found in the sorted
    delta^2) against the elementwise path, for any block size: radii sorted and not, at the wall,
    on the series boundary |kappa2| delta^2 = Z_SERIES, grids and random kappa2 of both signs."""
    import kappamap.models as models

    monkeypatch.setattr(models, "TABLE_BLOCK", block)
    rng = np.random.default_rng(7)
    cases = [(np.array([R_OUT - 1.0, R_OUT - 0.5, R_OUT, 1.0]), np.array([-Z_SERIES, Z_SERIES, 0.0, 2.0, -3.0]))]
    for i in range(40):
        r = rng.uniform(0.3, R_OUT, int(rng.integers(1, 300)))
        r = np.sort(r) if i % 2 else r
        s = np.linspace(-3.0, 3.0, int(rng.integers(1, 700))) if i % 3 else rng.uniform(-3.0, 3.0, 50)
        cases.append((r, s * np.abs(s)))
    for r, k2 in cases:
        table = screened_basis(r[None, :], k2[:, None], R_OUT)
        rr, kk = np.broadcast_arrays(r[None, :], k2[:, None])
        np.testing.assert_array_equal(table, screened_basis(rr, kk, R_OUT))  # 2-D, not a row and a column
