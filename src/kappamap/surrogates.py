"""Surrogate inflation runs with real noise and a known truth (for calibrating the decision rule).

A surrogate keeps a real run's geometry and the structure of its noise and
replaces its signal by a known radial profile:

1. **Noise.** The run's radial displacements minus its classical fit
   (amplitude by least squares on the particles, the model of
   :func:`kappamap.models.classical_basis`).
2. **Clean.** On every shell the ``1 <= l <= l_remove`` spherical-harmonic
   patterns of that residual are removed by least squares (with a radial slope
   column; ``l_remove`` 2 by default).  They are the packing's system-scale
   translation and shape response; a sign flip would turn them into spurious
   isotropic noise.  In larger packings more of the residual's power sits in
   coherent low-l patterns: at N = 42876 the ``l = 3`` ones must go too for the
   surrogates to match the seed scatter (validation/calibrate.py ``--l-remove
   auto`` chooses the degree per size from the seeds; docs/error-model.md).
3. **Flip.** The residual's sign is flipped at random per angular sector. The
   sectors are the 12 Voronoi cones of the vertices of an icosahedron (equal
   solid angle, 1.05 sr each), randomly rotated for every surrogate; a cone
   spans all shells, so the radial correlation of the noise is kept.  With 12
   sectors there are 2**12 sign patterns before the rotation.
4. **Shell-mean noise (optional).** ``shell_mean_factor`` scales each
   shell's mean deviation by ``sqrt(g(r_mean / r_out))``; the default (None)
   keeps the flipped field as it is.  Measured against the seed scatter
   (validation/calibrate.py, docs/error-model.md), the plain flips give a
   shell-mean variance of 0.6-1.8 (median 1.1) times the seed variance, while
   scaling with ``SPECTRAL_CORRECTION`` gave 0.4-0.8; so no scaling.
5. **Truth.** A known profile ``truth(r)`` is added at every particle's radius.

All functions are pure (the random generator is an argument).  Lengths in lj length.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from kappamap.models import classical_basis
from kappamap.profile import RadialDisplacement
from kappamap.shellnoise import real_harmonics, variance_factor

__all__ = ["SECTOR_DIRECTIONS", "sector_index", "classical_amplitude", "clean_residual", "surrogate",
           "shell_mean_radius", "DEFAULT_RADIAL_BLOCK", "DEFAULT_L_REMOVE"]

#: highest spherical-harmonic degree removed from the residual per shell before the flips
#: (see :func:`clean_residual` and docs/error-model.md).
DEFAULT_L_REMOVE = 2

#: shells per radial block of independent sign flips (see :func:`surrogate` and docs/error-model.md).
DEFAULT_RADIAL_BLOCK: int | None = None


def _icosahedron() -> NDArray[np.float64]:
    g = (1 + 5**0.5) / 2
    v = []
    for a in (-1.0, 1.0):
        for b in (-g, g):
            v += [(0.0, a, b), (a, b, 0.0), (b, 0.0, a)]
    v = np.array(v)
    return v / np.linalg.norm(v, axis=1)[:, None]


#: The 12 sector centres (unit vectors): vertices of an icosahedron.
SECTOR_DIRECTIONS = _icosahedron()


def sector_index(unit: NDArray[np.float64], rotation: NDArray[np.float64] | None = None) -> NDArray[np.int64]:
    """Index (0..11) of the icosahedral cone of each unit vector.

    Parameters
    ----------
    unit : ndarray, shape (n, 3)
        Unit vectors.
    rotation : ndarray, shape (3, 3), optional
        Rotation applied to the sector centres.
    """
    centres = SECTOR_DIRECTIONS if rotation is None else SECTOR_DIRECTIONS @ rotation.T
    return np.argmax(np.asarray(unit) @ centres.T, axis=1)


def classical_amplitude(r: NDArray[np.float64], d_r: NDArray[np.float64], r_out: float,
                        r_min: float = 0.0, r_max: float | None = None) -> float:
    """Least-squares amplitude of the classical model on the particles in ``[r_min, r_max]``.

    Returns
    -------
    float
        Dimensionless amplitude ``A`` of ``A (r_out**3 / r**2 - r)``.
    """
    r_max = r_out if r_max is None else r_max
    sel = (r >= r_min) & (r <= r_max) & np.isfinite(d_r)
    b = classical_basis(r[sel], r_out)
    return float(np.sum(b * d_r[sel]) / np.sum(b * b))


def clean_residual(rd: RadialDisplacement, r_out: float, edges: NDArray[np.float64],
                   l_remove: int = DEFAULT_L_REMOVE, r_min: float = 0.0) -> tuple[NDArray[np.float64], float]:
    """The run's residual about its classical fit, without the ``1 <= l <= l_remove`` patterns per shell.

    Parameters
    ----------
    rd : RadialDisplacement
        A real run.
    r_out : float
        Wall radius [lj length].
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length].
    l_remove : int
        Highest degree removed (the ``l = 0`` part, the shell mean of the
        residual, is kept: it is that run's own shell-mean noise).
    r_min : float
        Inner end of the classical fit [lj length].

    Returns
    -------
    residual : ndarray, shape (n,)
        Cleaned residual [lj length] (NaN outside the shells).
    amplitude : float
        The classical amplitude subtracted (dimensionless).
    """
    amp = classical_amplitude(rd.r, rd.d_r, r_out, r_min=r_min)
    res = rd.d_r - amp * classical_basis(rd.r, r_out)
    out = np.full(len(res), np.nan)
    idx = np.searchsorted(edges, rd.r, side="right") - 1
    n_coef = (l_remove + 1) ** 2
    for k in range(len(edges) - 1):
        sel = idx == k
        nk = int(np.count_nonzero(sel))
        if nk == 0:
            continue
        if nk < 3 * (n_coef + 1):
            out[sel] = res[sel]  # too few particles to fit the patterns: kept as they are
            continue
        u = rd.rel_before[sel] / rd.r[sel, None]
        X = np.column_stack([real_harmonics(u, l_remove), rd.r[sel] - rd.r[sel].mean()])
        gram = np.einsum("ij,ik->jk", X, X)
        coef = np.linalg.solve(gram, np.einsum("ij,i->j", X, res[sel]))
        coef[0] = 0.0  # keep the l = 0 part
        out[sel] = res[sel] - X @ coef
    return out, amp


def shell_mean_radius(r: NDArray[np.float64], edges: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean radius of the particles in each shell.

    Parameters
    ----------
    r : ndarray, shape (n,)
        Particle radii [lj length].
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length]; a shell holds ``edges[k] <= r < edges[k + 1]``.

    Returns
    -------
    ndarray, shape (n_shells,)
        [lj length]; NaN for an empty shell.
    """
    idx = np.searchsorted(edges, r, side="right") - 1
    n_shells = len(edges) - 1
    inside = (idx >= 0) & (idx < n_shells)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (np.bincount(idx[inside], weights=r[inside], minlength=n_shells)
                / np.bincount(idx[inside], minlength=n_shells))


def _random_rotation(rng: np.random.Generator) -> NDArray[np.float64]:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def surrogate(
    rd: RadialDisplacement,
    residual: NDArray[np.float64],
    truth: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    edges: NDArray[np.float64],
    r_out: float,
    rng: np.random.Generator,
    *,
    shell_mean_factor: tuple[float, ...] | None = None,
    radial_block: int | None = DEFAULT_RADIAL_BLOCK,
) -> RadialDisplacement:
    """One surrogate run: known truth plus the sign-flipped real residual.

    Parameters
    ----------
    rd : RadialDisplacement
        The real run (its geometry is kept).
    residual : ndarray, shape (n,)
        From :func:`clean_residual` [lj length].
    truth : callable
        ``truth(r)`` -> radial displacement [lj length] at radii ``r``.
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length] (for the shell-mean scaling).
    r_out : float
        Wall radius [lj length].
    rng : numpy.random.Generator
        Source of the rotation and the signs.
    shell_mean_factor : tuple of float or None
        Coefficients of the variance factor ``g(x)`` (see
        :func:`kappamap.shellnoise.variance_factor`) that scales each shell's
        mean deviation by ``sqrt(g)``; None keeps the flipped field as it is.
    radial_block : int or None
        Signs are drawn independently per sector and per block of this many
        consecutive shells (block boundaries on shell edges, at a random
        phase); None: one sign per sector for all shells (cones spanning the
        whole radius).  Default :data:`DEFAULT_RADIAL_BLOCK`.

    Returns
    -------
    RadialDisplacement
        ``rd`` with ``d_r`` replaced (the 3D displacement is the radial one).
    """
    unit = rd.rel_before / rd.r[:, None]
    sector = sector_index(unit, _random_rotation(rng))
    if radial_block is None:
        signs = rng.choice([-1.0, 1.0], size=len(SECTOR_DIRECTIONS))
        flip = signs[sector]
    else:
        if int(radial_block) < 1:
            raise ValueError(f"radial_block must be a positive number of shells or None, got {radial_block}")
        m = int(radial_block)
        shell = np.clip(np.searchsorted(edges, rd.r, side="right") - 1, 0, len(edges) - 2)
        block = (shell + int(rng.integers(m))) // m
        signs = rng.choice([-1.0, 1.0], size=(int(block.max()) + 1, len(SECTOR_DIRECTIONS)))
        flip = signs[block, sector]
    noise = flip * np.nan_to_num(residual)
    if shell_mean_factor is not None:
        idx = np.searchsorted(edges, rd.r, side="right") - 1
        n_shells = len(edges) - 1
        inside = (idx >= 0) & (idx < n_shells)
        cnt = np.bincount(idx[inside], minlength=n_shells)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.bincount(idx[inside], weights=noise[inside], minlength=n_shells) / cnt
        factor = np.sqrt(variance_factor(shell_mean_radius(rd.r, edges) / r_out, shell_mean_factor))
        shift = np.where(cnt > 0, (factor - 1.0) * mean, 0.0)
        noise[inside] += shift[idx[inside]]
    d_r = truth(rd.r) + noise
    return dataclasses.replace(rd, d_r=d_r, displacement=unit * d_r[:, None])


def screened_truth(kappa: float, d0: float, r_in: float, r_out: float) -> Callable[[NDArray], NDArray]:
    """Screened profile with ``kappa`` [1/lj length] and ``d_r(r_in) = d0`` [lj length]."""
    from kappamap.models import d0_from_amplitude, screened_model

    amp = d0 / d0_from_amplitude(1.0, kappa * kappa, r_in, r_out)
    return lambda r: screened_model(np.asarray(r, dtype=float), amp, kappa * kappa, r_out)


def classical_truth(amplitude: float, r_out: float) -> Callable[[NDArray], NDArray]:
    """Classical profile ``amplitude (r_out**3 / r**2 - r)`` [lj length]."""
    return lambda r: amplitude * classical_basis(np.asarray(r, dtype=float), r_out)


__all__ += ["screened_truth", "classical_truth"]
del math
