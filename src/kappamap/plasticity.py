"""Non-affine displacements (Falk & Langer's D2min) caused by the inflation.

The contact changes say *that* the packing rearranged; D2min says *where* and
how much of each sphere's neighbourhood moved non-affinely.  For sphere i with
neighbours j within ``cutoff`` in the state before inflation, with
d_ij = x_j - x_i before and du_ij = u_j - u_i the difference of the
displacements u = x_after - x_before, the best local strain E_i minimises

    D2min_i = min_E sum_j |du_ij - E d_ij|^2 ,

so that E_i = Z_i Y_i^-1 with Z_i = sum_j du_ij d_ij^T, Y_i = sum_j d_ij d_ij^T,
and D2min_i = sum_j |du_ij|^2 - tr(Z_i Y_i^-1 Z_i^T).  Working with du rather
than with the positions after inflation keeps the subtraction well conditioned
when the response is nearly affine.  The dimensionless *non-affine fraction*
D2min_i / sum_j |du_ij|^2 lies in [0, 1]: 0 for a locally affine neighbourhood,
1 when none of the relative motion is a local strain.  Disordered packings respond
non-affinely even in linear elasticity, the more so near jamming, so neither
number is a plastic/elastic switch: compare them across inflations and k_n.

Falk, M. L. & Langer, J. S., Phys. Rev. E 57, 7192 (1998).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

MIN_NEIGHBOURS = 4
"""Fewer neighbours than this leave the local strain (9 numbers) poorly determined; D2min is NaN."""


@dataclass(frozen=True)
class NonAffine:
    """Per-sphere non-affine measures.

    Attributes
    ----------
    d2min : ndarray, shape (n,)
        D2min [lj length^2]; NaN where a sphere has fewer than
        :data:`MIN_NEIGHBOURS` neighbours or they span less than 3 dimensions.
    fraction : ndarray, shape (n,)
        D2min over sum_j |du_ij|^2 [dimensionless, 0..1]; NaN where D2min is NaN
        or the neighbourhood did not move relative to the sphere.
    n_neighbours : ndarray of int, shape (n,)
        Neighbours within the cutoff in the state before inflation.
    """

    d2min: NDArray[np.float64]
    fraction: NDArray[np.float64]
    n_neighbours: NDArray[np.int64]


def _per_sphere_sum(index: NDArray[np.int64], values: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Sum rows of ``values`` (shape (m, 3, 3) or (m,)) into ``n`` spheres by ``index``."""
    flat = values.reshape(len(values), -1)
    out = np.empty((n, flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.bincount(index, weights=flat[:, k], minlength=n)
    return out.reshape((n,) + values.shape[1:])


def non_affine(before: NDArray[np.float64], after: NDArray[np.float64], cutoff: float) -> NonAffine:
    """D2min and the non-affine fraction of every sphere.

    Parameters
    ----------
    before, after : ndarray, shape (n, 3)
        Positions [lj length] of the same spheres (same row order) before and
        after the inflation.
    cutoff : float
        Neighbour cutoff [lj length], applied to the state before inflation.

    Returns
    -------
    NonAffine
    """
    before = np.asarray(before, dtype=float)
    after = np.asarray(after, dtype=float)
    if before.shape != after.shape or before.ndim != 2 or before.shape[1] != 3:
        raise ValueError(f"positions must both have shape (n, 3); got {before.shape} and {after.shape}")
    if not cutoff > 0:
        raise ValueError(f"cutoff must be positive, got {cutoff}")
    n = len(before)
    pairs = cKDTree(before).query_pairs(cutoff, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = before[j] - before[i]
    du = (after[j] - before[j]) - (after[i] - before[i])
    # each pair counts for both spheres; the outer products are even in the sign of (d, du)
    index = np.concatenate([i, j])
    zz = np.einsum("pa,pb->pab", du, d)
    yy = np.einsum("pa,pb->pab", d, d)
    z = _per_sphere_sum(index, np.concatenate([zz, zz]), n)
    y = _per_sphere_sum(index, np.concatenate([yy, yy]), n)
    total = _per_sphere_sum(index, np.tile(np.einsum("pa,pa->p", du, du), 2), n)
    n_neighbours = np.bincount(index, minlength=n)

    d2min = np.full(n, np.nan)
    ok = n_neighbours >= MIN_NEIGHBOURS
    ok[ok] = np.linalg.matrix_rank(y[ok]) == 3
    if np.any(ok):
        # tr(Z Y^-1 Z^T) = sum over rows of Z of z_r . (Y^-1 z_r); Y is symmetric positive definite
        solved = np.linalg.solve(y[ok], np.swapaxes(z[ok], 1, 2))  # Y^-1 Z^T, shape (m, 3, 3)
        explained = np.einsum("mab,mba->m", z[ok], solved)
        d2min[ok] = np.maximum(total[ok] - explained, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(total > 0, d2min / total, np.nan)
    return NonAffine(d2min=d2min, fraction=fraction, n_neighbours=n_neighbours)


def non_affine_summary(result: NonAffine, exclude: NDArray[np.bool_] | None = None) -> dict[str, float]:
    """Scalar summaries of :func:`non_affine` for the run record.

    Parameters
    ----------
    result : NonAffine
    exclude : ndarray of bool, shape (n,), optional
        Spheres left out (e.g. the inflated centre, whose growth is imposed).

    Returns
    -------
    dict
        ``d2min_mean`` and ``d2min_max`` [lj length^2], ``nonaffine_fraction_median``
        and ``nonaffine_fraction_mean`` [dimensionless], and ``d2min_spheres``, the
        number of spheres with a defined D2min.
    """
    keep = np.isfinite(result.d2min)
    if exclude is not None:
        keep &= ~np.asarray(exclude, dtype=bool)
    d2, frac = result.d2min[keep], result.fraction[keep]
    frac = frac[np.isfinite(frac)]
    nan = float("nan")
    return {
        "d2min_mean": float(d2.mean()) if d2.size else nan,
        "d2min_max": float(d2.max()) if d2.size else nan,
        "nonaffine_fraction_median": float(np.median(frac)) if frac.size else nan,
        "nonaffine_fraction_mean": float(frac.mean()) if frac.size else nan,
        "d2min_spheres": int(keep.sum()),
    }
