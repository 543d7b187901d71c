"""D2min against closed forms (affine motions give zero) and a brute-force least-squares reference."""

import numpy as np
import pytest

from kappamap.plasticity import MIN_NEIGHBOURS, non_affine, non_affine_summary

CUTOFF = 2.0


def cloud(n=600, seed=0):
    """Random points at unit mean spacing in a cube (lj length)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, n ** (1 / 3), size=(n, 3))


def test_affine_motion_has_no_non_affine_part():
    x = cloud()
    rng = np.random.default_rng(1)
    strain = 1e-3 * rng.normal(size=(3, 3))
    angle = 0.2  # a finite rotation is affine too
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    y = x @ (rotation @ (np.eye(3) + strain)).T + np.array([0.3, -0.1, 2.0])
    result = non_affine(x, y, CUTOFF)
    defined = np.isfinite(result.d2min)
    assert defined.mean() > 0.95
    # relative displacements of neighbours are O(0.1) lj length here, so sum_j |du_ij|^2 = O(1)
    assert np.nanmax(result.d2min) < 1e-12
    assert np.nanmax(result.fraction) < 1e-10


def test_matches_brute_force_least_squares():
    x = cloud(n=300, seed=2)
    rng = np.random.default_rng(3)
    y = x + 0.01 * rng.normal(size=x.shape) + 0.002 * x @ rng.normal(size=(3, 3)).T
    result = non_affine(x, y, CUTOFF)
    u = y - x
    checked = 0
    for i in range(0, len(x), 7):
        dist = np.linalg.norm(x - x[i], axis=1)
        nb = np.flatnonzero((dist < CUTOFF) & (np.arange(len(x)) != i))
        assert result.n_neighbours[i] == len(nb)
        if len(nb) < MIN_NEIGHBOURS:
            assert np.isnan(result.d2min[i])
            continue
        d, du = x[nb] - x[i], u[nb] - u[i]
        e_t, *_ = np.linalg.lstsq(d, du, rcond=None)  # du ~ d @ E^T
        residual = np.sum((du - d @ e_t) ** 2)
        assert result.d2min[i] == pytest.approx(residual, rel=1e-8, abs=1e-15)
        assert result.fraction[i] == pytest.approx(residual / np.sum(du**2), rel=1e-8)
        checked += 1
    assert checked > 30


def test_a_single_kick_is_seen_only_in_its_neighbourhood():
    x = cloud(seed=4)
    kicked = int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))
    y = x.copy()
    y[kicked] += [0.05, 0.0, 0.0]
    result = non_affine(x, y, CUTOFF)
    near = np.linalg.norm(x - x[kicked], axis=1) < CUTOFF
    assert np.all(result.d2min[near & np.isfinite(result.d2min)] > 0)
    far = ~near & np.isfinite(result.d2min)
    assert np.all(result.d2min[far] == 0)
    assert np.nanmax(result.fraction) <= 1 + 1e-12


def test_spheres_without_enough_neighbours_are_nan_and_summary_skips_them():
    x = np.vstack([cloud(n=200, seed=5), [[100.0, 100.0, 100.0]]])
    y = x + 1e-3
    result = non_affine(x, y, CUTOFF)
    assert result.n_neighbours[-1] == 0 and np.isnan(result.d2min[-1])
    exclude = np.zeros(len(x), dtype=bool)
    exclude[0] = True
    summary = non_affine_summary(result, exclude=exclude)
    assert summary["d2min_spheres"] == int(np.isfinite(result.d2min[1:]).sum())
    assert np.isfinite(summary["d2min_mean"])


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="shape"):
        non_affine(np.zeros((4, 3)), np.zeros((5, 3)), CUTOFF)
    with pytest.raises(ValueError, match="cutoff"):
        non_affine(np.zeros((4, 3)), np.zeros((4, 3)), 0.0)
