"""Radial displacement models for a sphere inflated inside a fixed spherical wall.

Both models solve, for the radial component ``d(r)`` of a spherically symmetric
displacement field, the equation (the paper's Eq. (Bessel))

    d'' + 2 d'/r - 2 d/r**2 = -kappa2 * d ,        d(r_out) = 0 ,

where ``kappa2`` is SIGNED:

* ``kappa2 = 0``: classical (quasi-elastic) elasticity,
  ``d(r) = A (r_out**3 / r**2 - r)``.
* ``kappa2 = kappa**2 > 0``: dipole screening; spherical Bessel functions of
  order 1, ``j1(kappa r)``, ``y1(kappa r)`` (the paper's Eq. (amazing), whose
  "J1, Y1" must be read as the *spherical* functions; the cylindrical ones do
  not solve this equation).
* ``kappa2 = -q**2 < 0``: modified spherical Bessel functions ``i1(q r)``,
  ``k1(q r)``; a legitimate fit branch (imaginary kappa), not an error.

Every model is ``d(r) = amplitude * basis(r)``: the amplitude is a free linear
parameter, so the fit profiles it out analytically.  The paper writes the same
family with ``(d0, r_in)``; these two numbers only enter through
``amplitude = d0 / basis(r_in)``, so floating ``r_in`` as in the paper is the
same as floating the amplitude.  ``d0 = amplitude * basis(r_in)`` is computed
by :func:`d0_from_amplitude`.

Normalisation of the screened basis
-----------------------------------
With ``R = r_out`` and ``Delta = R - r``:

* ``kappa2 > 0``: ``b(r) = 3 k R**2 [j1(k r) y1(k R) - y1(k r) j1(k R)]``
* ``kappa2 < 0``: ``b(r) = (6 q R**2 / pi) w(q R) [k1(q r) i1(q R) - i1(q r) k1(q R)]``
  with ``w(x) = exp(-x) (1 + x + x**2/2)``, evaluated with the exponentially scaled
  ``exp(-t) i1(t)`` and ``exp(t) k1(t)`` (closed forms, checked against
  ``scipy.special.spherical_in/spherical_kn`` in the tests) so nothing
  overflows for any ``q R``.

The prefactors are constants in ``r`` and are chosen so that ``b`` tends to
the classical basis ``R**3/r**2 - r`` as ``kappa2 -> 0`` from either side; the
oscillatory prefactor ``3 k R**2`` never vanishes (no division by a Bessel
value that can pass through zero).  ``w`` is ``1 - (qR)**3/6 + ...``, so ``b``
is continuous and once differentiable in ``kappa2`` at 0.  Both branches are
the analytic continuation of one entire function of ``kappa2``:

    b(r) = w * (3 / r**2) [Delta**3 F1(z) + r R Delta F0(z)],  z = -kappa2 Delta**2,
    F0(z) = sum_k z**k / (2k+1)!            (= sin x / x,   x**2 = -z)
    F1(z) = sum_k 2(k+1) z**k / (2k+3)!     (= j1(x) / x)

which is used (as a power series) wherever ``|z| <= 1``: small ``|kappa| r``
and points near the wall, where the Bessel cross products cancel.

All lengths in LAMMPS ``units lj`` ("lj length"); ``kappa2`` in lj length**-2;
the amplitude is dimensionless.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "classical_basis",
    "classical_model",
    "classical_from_d0",
    "screened_basis",
    "screened_model",
    "screened_from_d0",
    "d0_from_amplitude",
    "Z_SERIES",
]

#: Largest ``|kappa2| * (r_out - r)**2`` at which the power series is used.
Z_SERIES = 1.0
_N_SERIES = 14  # terms; the remainder at |z| = 1 is below 1e-30


def classical_basis(r: ArrayLike, r_out: float) -> NDArray[np.float64]:
    """Classical basis ``r_out**3 / r**2 - r``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Radii, ``r > 0`` [lj length].
    r_out : float
        Wall radius [lj length].

    Returns
    -------
    ndarray, shape (n,)
        Basis values [lj length]; zero at ``r = r_out``.
    """
    r = np.asarray(r, dtype=float)
    return r_out**3 / r**2 - r


def classical_model(r: ArrayLike, amplitude: float, r_out: float) -> NDArray[np.float64]:
    """Classical radial displacement ``d(r) = amplitude * (r_out**3/r**2 - r)``.

    This is ``A (r - r_out**3/r**2)`` with ``A = -amplitude``; the sign is chosen
    so that a positive amplitude is an outward displacement for ``r < r_out``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Radii [lj length].
    amplitude : float
        Dimensionless amplitude.
    r_out : float
        Wall radius [lj length].

    Returns
    -------
    ndarray, shape (n,)
        ``d_r(r)`` [lj length].
    """
    return amplitude * classical_basis(r, r_out)


def classical_from_d0(r: ArrayLike, d0: float, r_in: float, r_out: float) -> NDArray[np.float64]:
    """Paper form ``d0 r_in**2 (r**3 - r_out**3) / (r**2 (r_in**3 - r_out**3))``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Radii [lj length].
    d0 : float
        Displacement at ``r_in`` [lj length].
    r_in, r_out : float
        Inner and outer radius [lj length].

    Returns
    -------
    ndarray, shape (n,)
        ``d_r(r)`` [lj length]; ``d_r(r_in) = d0``, ``d_r(r_out) = 0``.
    """
    r = np.asarray(r, dtype=float)
    return d0 * r_in**2 * (r**3 - r_out**3) / (r**2 * (r_in**3 - r_out**3))


def _series_f0_f1(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Power series of F0(z) = sum z^k/(2k+1)! and F1(z) = sum 2(k+1) z^k/(2k+3)!."""
    c0 = [1.0 / math.factorial(2 * k + 1) for k in range(_N_SERIES)]
    c1 = [2.0 * (k + 1) / math.factorial(2 * k + 3) for k in range(_N_SERIES)]
    f0 = np.full_like(z, c0[-1])
    f1 = np.full_like(z, c1[-1])
    for k in range(_N_SERIES - 2, -1, -1):
        f0 = f0 * z + c0[k]
        f1 = f1 * z + c1[k]
    return f0, f1


def _w(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp(-x) (1 + x + x^2/2): scale of the modified branch, 1 - x^3/6 + O(x^4)."""
    return np.exp(-x) * (1.0 + x + 0.5 * x * x)


def _scaled_i1(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp(-t) i1(t), i1 = modified spherical Bessel function of the first kind.

    ``i1(t) = (t cosh t - sinh t) / t**2 = sqrt(pi / (2t)) I_{3/2}(t)``; evaluated
    as ``[(t - 1) + (t + 1) exp(-2t)] / (2 t**2)`` (exponentially scaled, no
    overflow) for ``t > 1`` and as ``exp(-t) t F1(t**2)`` (power series, no
    cancellation) for ``t <= 1``.  Equal to ``scipy.special.ive(1.5, t) *
    sqrt(pi / (2t))`` to rounding (tested), without its cost.
    """
    out = np.empty_like(t)
    big = t > 1.0
    tb = t[big]
    out[big] = ((tb - 1.0) + (tb + 1.0) * np.exp(-2.0 * tb)) / (2.0 * tb * tb)
    ts = t[~big]
    out[~big] = np.exp(-ts) * ts * _series_f0_f1(ts * ts)[1]
    return out


def _scaled_k1(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp(t) k1(t) in scipy's convention k1(t) = (pi/2) exp(-t) (1/t + 1/t^2)."""
    return 0.5 * np.pi * (1.0 / t + 1.0 / (t * t))


def screened_basis(r: ArrayLike, kappa2: ArrayLike, r_out: float) -> NDArray[np.float64]:
    """Screened basis ``b(r; kappa2)`` with ``b(r_out) = 0`` (see module docstring).

    Solves ``b'' + 2 b'/r - 2 b/r**2 = -kappa2 b`` and tends to
    ``r_out**3/r**2 - r`` as ``kappa2 -> 0`` from either side.

    Parameters
    ----------
    r : array_like
        Radii, ``r > 0`` [lj length].
    kappa2 : array_like
        Signed ``kappa**2`` [lj length**-2]; broadcast against ``r`` (e.g.
        shape (m, 1) against (n,) gives an (m, n) table).
    r_out : float
        Wall radius [lj length].

    Returns
    -------
    ndarray, broadcast shape of ``r`` and ``kappa2``
        Basis values [lj length]; finite for any finite ``kappa2``.
    """
    r, k2 = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(kappa2, dtype=float))
    R = float(r_out)
    out = np.empty(r.shape, dtype=float)
    delta = R - r
    z = -k2 * delta**2
    q_abs = np.sqrt(np.abs(k2))
    scale = np.where(k2 < 0, _w(q_abs * R), 1.0)

    ser = np.abs(z) <= Z_SERIES
    if ser.any():
        f0, f1 = _series_f0_f1(z[ser])
        rs, ds = r[ser], delta[ser]
        out[ser] = scale[ser] * 3.0 / rs**2 * (ds**3 * f1 + rs * R * ds * f0)

    osc = ~ser & (k2 > 0)
    if osc.any():
        # 3 k R^2 [j1(k r) y1(k R) - y1(k r) j1(k R)] in closed form: with j1(x) = (sin x - x cos x)/x^2
        # and y1(x) = -(cos x + x sin x)/x^2 the cross product is
        # [(1 + k^2 r R) sin(k (R - r)) - k (R - r) cos(k (R - r))] / (k^2 r R)^2
        # (one sine and one cosine; no cancellation between large products as k r grows)
        k = q_abs[osc]
        rr = r[osc]
        phase = k * delta[osc]
        out[osc] = 3.0 * ((1.0 + k * k * rr * R) * np.sin(phase) - phase * np.cos(phase)) / (k**3 * rr * rr)

    mod = ~ser & (k2 < 0)
    if mod.any():
        q = q_abs[mod]
        a, b = q * r[mod], q * R
        # (6 q R^2/pi) w(b) [k1(a) i1(b) - i1(a) k1(b)], w(b) = e^{-b} (1 + b + b^2/2)
        poly = 1.0 + b + 0.5 * b * b
        term1 = np.exp(-a) * _scaled_k1(a) * _scaled_i1(b)
        term2 = np.exp(a - 2.0 * b) * _scaled_i1(a) * _scaled_k1(b)
        out[mod] = 6.0 * q * R**2 / np.pi * poly * (term1 - term2)
    return out


def screened_model(
    r: ArrayLike, amplitude: float, kappa2: float, r_out: float
) -> NDArray[np.float64]:
    """Screened radial displacement ``amplitude * screened_basis(r, kappa2, r_out)``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Radii [lj length].
    amplitude : float
        Dimensionless amplitude.
    kappa2 : float
        Signed ``kappa**2`` [lj length**-2].
    r_out : float
        Wall radius [lj length].

    Returns
    -------
    ndarray, shape (n,)
        ``d_r(r)`` [lj length].
    """
    return amplitude * screened_basis(r, kappa2, r_out)


def screened_from_d0(
    r: ArrayLike, d0: float, kappa2: float, r_in: float, r_out: float
) -> NDArray[np.float64]:
    """Paper form, Eq. (amazing): ``d_r(r_in) = d0``, ``d_r(r_out) = 0``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Radii [lj length].
    d0 : float
        Displacement at ``r_in`` [lj length].
    kappa2 : float
        Signed ``kappa**2`` [lj length**-2].
    r_in, r_out : float
        Inner and outer radius [lj length].

    Returns
    -------
    ndarray, shape (n,)
        ``d_r(r)`` [lj length]; all NaN if ``basis(r_in) = 0`` (an oscillatory
        solution with a node at ``r_in``, where ``d0`` cannot fix the amplitude).
    """
    b_in = float(screened_basis(r_in, kappa2, r_out))
    if b_in == 0.0:
        return np.full(np.shape(r), np.nan)
    return d0 / b_in * screened_basis(r, kappa2, r_out)


def d0_from_amplitude(amplitude: float, kappa2: float, r_in: float, r_out: float) -> float:
    """Model displacement at ``r_in``: ``amplitude * screened_basis(r_in, kappa2, r_out)``.

    ``kappa2 = 0`` gives the classical value.

    Parameters
    ----------
    amplitude : float
        Dimensionless amplitude.
    kappa2 : float
        Signed ``kappa**2`` [lj length**-2].
    r_in, r_out : float
        Inner and outer radius [lj length].

    Returns
    -------
    float
        ``d0`` [lj length].
    """
    return float(amplitude * screened_basis(r_in, kappa2, r_out))
