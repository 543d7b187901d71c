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
  with ``w(x) = exp(-x) (1 + x + x**2/2)``.

Both cross products are evaluated in closed form with elementary functions
(``a = k r`` or ``q r``, ``b = k R`` or ``q R``, ``u = b - a``):
``3 [(1 + a b) sin u - u cos u] / (k**3 r**2)`` and
``3 (1 + b + b**2/2) [(a + 1)(b - 1) exp(-a) - (a - 1)(b + 1) exp(a - 2b)] / (2 q**3 r**2)``,
which nothing overflows for any ``q R`` (checked against
``scipy.special.spherical_jn/yn/in/kn`` in the tests).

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
_N_SERIES = 11  # terms; the first one left out is below 4e-23 at |z| = 1 (double precision: 1.1e-16)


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


_SERIES_C0 = [1.0 / math.factorial(2 * k + 1) for k in range(_N_SERIES)]
_SERIES_C1 = [2.0 * (k + 1) / math.factorial(2 * k + 3) for k in range(_N_SERIES)]
_SERIES_C01 = np.array([_SERIES_C0, _SERIES_C1]).T[:, :, None]  # (term, series, 1)


def _series_f0_f1(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Power series of F0(z) = sum z^k/(2k+1)! and F1(z) = sum 2(k+1) z^k/(2k+3)!."""
    # both series in one Horner loop over a (2, n) array: the same operations per element as two
    # loops, half the numpy calls (the arrays are short, so the calls are the cost)
    z = np.asarray(z, dtype=float)
    flat = z.reshape(1, -1)
    f = np.repeat(_SERIES_C01[-1], flat.shape[1], axis=1)
    for k in range(_N_SERIES - 2, -1, -1):
        f *= flat
        f += _SERIES_C01[k]
    return f[0].reshape(z.shape), f[1].reshape(z.shape)


def _w(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp(-x) (1 + x + x^2/2): scale of the modified branch, 1 - x^3/6 + O(x^4)."""
    return np.exp(-x) * (1.0 + x + 0.5 * x * x)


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
    r_in, k2_in = np.asarray(r, dtype=float), np.asarray(kappa2, dtype=float)
    if r_in.ndim == 2 and k2_in.ndim == 2 and r_in.shape[0] == 1 and k2_in.shape[1] == 1:
        return _basis_rows(r_in[0], k2_in[:, 0], float(r_out))
    r, k2 = np.broadcast_arrays(r_in, k2_in)
    R = float(r_out)
    out = np.empty(r.shape, dtype=float)
    delta = R - r
    z = -k2 * delta**2
    ser = np.abs(z) <= Z_SERIES
    if ser.any():
        rs, ds, ks = r[ser], delta[ser], k2[ser]
        out[ser] = _series_branch(z[ser], _series_scale(ks, R), rs**2, ds**3, rs * R * ds)
    osc = ~ser & (k2 > 0)
    if osc.any():
        out[osc] = _oscillatory(r[osc], delta[osc], np.sqrt(k2[osc]), R)
    mod = ~ser & (k2 < 0)
    if mod.any():
        out[mod] = _modified(r[mod], np.sqrt(-k2[mod]), R)
    return out


def _series_scale(k2: NDArray, R: float) -> NDArray:
    """Factor of the series form: w(|kappa| R) on the modified branch (kappa2 < 0), else 1."""
    return np.where(k2 < 0, _w(np.sqrt(np.abs(k2)) * R), 1.0)


def _series_branch(z: NDArray, scale: NDArray, r2: NDArray, delta3: NDArray, r_r_delta: NDArray) -> NDArray:
    """The power series form (|z| <= Z_SERIES), from ``z``, :func:`_series_scale` and ``r**2``,
    ``delta**3``, ``r R delta`` (given, so that the table path computes them once per row or column)."""
    f0, f1 = _series_f0_f1(z)
    return scale * 3.0 / r2 * (delta3 * f1 + r_r_delta * f0)


def _oscillatory(r: NDArray, delta: NDArray, k: NDArray, R: float) -> NDArray:
    """3 k R^2 [j1(k r) y1(k R) - y1(k r) j1(k R)] in closed form.

    With j1(x) = (sin x - x cos x)/x^2 and y1(x) = -(cos x + x sin x)/x^2 the
    cross product is [(1 + k^2 r R) sin(k (R - r)) - k (R - r) cos(k (R - r))] / (k^2 r R)^2:
    no cancellation between large products as k r grows.  Sine and cosine come
    from one tangent of the half phase, ``t = tan(u / 2)``: ``sin u = 2 t / (1 + t^2)``,
    ``cos u = (1 - t^2) / (1 + t^2)`` (numpy's float64 tangent is vectorised, its
    sine and cosine are not; the values agree to a few 1e-16 of a row's largest).
    ``r``, ``delta`` and ``k`` broadcast (a row vector of radii against a column of
    ``k`` gives the table); the factors of ``r`` or ``k`` alone are computed on
    their own shapes, the rest in place.
    """
    phase = k * delta
    t = np.tan(0.5 * phase)
    tt = t * t
    k2 = k * k
    out = k2 * ((2.0 * R) * r)
    out += 2.0
    out *= t
    phase *= 1.0 - tt
    out -= phase
    tt += 1.0
    out /= tt
    out *= 3.0 / (k2 * k)
    out /= r * r
    return out


def _modified(r: NDArray, q: NDArray, R: float) -> NDArray:
    """(6 q R^2/pi) w(b) [k1(a) i1(b) - i1(a) k1(b)] in closed form, a = q r, b = q R.

    With w(b) = e^{-b} (1 + b + b^2/2), i1(x) = (x cosh x - sinh x)/x^2 and
    k1(x) = (pi/2) e^{-x} (x + 1)/x^2 the e^{-a-b} terms cancel, leaving
    3 (1 + b + b^2/2) [(a+1)(b-1) e^{-a} - (a-1)(b+1) e^{a-2b}] / (2 q^3 r^2):
    two exponentials, no overflow since a < b.  ``r`` and ``q`` broadcast as in
    :func:`_oscillatory`.
    """
    a, b = q * r, q * R
    # in place, the factors of a row (q) or a column (r) alone on their own shapes: the tables are
    # what costs
    grow = np.exp(a - 2.0 * b)
    out = a + 1.0
    out *= b - 1.0
    out *= np.exp(-a)
    a -= 1.0
    a *= b + 1.0
    a *= grow
    out -= a
    out *= 1.5 * (1.0 + b + 0.5 * b * b) / (q * q * q)
    out /= r * r
    return out


def _series_elements(abs_k2: NDArray, delta2: NDArray, rows: NDArray) -> tuple[NDArray, NDArray]:
    """Row and column indices of the elements of ``rows`` with ``abs_k2[row] * delta2[col] <= Z_SERIES``."""
    if not len(rows):
        return rows, rows
    order = np.argsort(delta2, kind="stable")
    with np.errstate(divide="ignore"):
        limit = Z_SERIES / abs_k2[rows] * (1.0 + 1e-9)
    counts = np.searchsorted(delta2[order], limit, side="right")
    total = int(counts.sum())
    if not total:
        return rows[:0], rows[:0]
    starts = np.cumsum(counts) - counts
    cand_rows = np.repeat(rows, counts)
    cand_cols = order[np.arange(total) - np.repeat(starts, counts)]
    keep = abs_k2[cand_rows] * delta2[cand_cols] <= Z_SERIES
    return cand_rows[keep], cand_cols[keep]


TABLE_BLOCK = 16384
"""Elements per block of rows of :func:`_basis_rows` (128 KiB per temporary)."""


def _basis_rows(r: NDArray, k2: NDArray, R: float) -> NDArray:
    """:func:`screened_basis` of every ``k2`` (rows) at every ``r`` (columns), shape (m, n).

    The same branches as the general path, evaluated row-wise (all radii of a
    row at once) and patched with the series where ``|z| <= Z_SERIES``:
    whole-row slices instead of element masks over the table.  The closed forms of a
    large table are made in blocks of rows of about :data:`TABLE_BLOCK` elements, so that
    their temporaries stay in the processor's cache (twice as fast for the grid of a joint
    fit; the same values).
    """
    out = np.empty((len(k2), len(r)), dtype=float)
    delta = R - r
    delta2 = delta**2
    # |z| = |k2| delta^2 exactly; a row whose every |z| is within Z_SERIES is all series
    abs_k2 = np.abs(k2)
    closed = abs_k2 * delta2.max() > Z_SERIES
    step = max(1, TABLE_BLOCK // max(len(r), 1))
    with np.errstate(all="ignore"):
        for rows, closed_form in (
                (np.flatnonzero(closed & (k2 > 0)), lambda k: _oscillatory(r[None, :], delta[None, :], k, R)),
                (np.flatnonzero(closed & (k2 < 0)), lambda k: _modified(r[None, :], k, R))):
            for i in range(0, len(rows), step):
                block = rows[i:i + step]
                # contiguous rows (the grid's) are written as a slice, no gather
                target = slice(block[0], block[-1] + 1) if block[-1] - block[0] == len(block) - 1 else block
                out[target] = closed_form(np.sqrt(np.abs(k2[block]))[:, None])
    r2, delta3, r_r_delta = r**2, delta**3, r * R * delta
    if not closed.all():  # whole rows of series: dense, the same arithmetic as the patch below
        k2_ser = k2[~closed]
        out[~closed] = _series_branch(np.multiply.outer(-k2_ser, delta2), _series_scale(k2_ser, R)[:, None],
                                      r2, delta3, r_r_delta)
    # the other rows' series elements: z, the scale and the radial factors only where it is used.
    # They are each row's smallest delta^2, found in the sorted delta^2 (candidates with a margin,
    # then the exact test |k2| delta^2 <= Z_SERIES) instead of a test over the whole table
    rows, cols = _series_elements(abs_k2, delta2, np.flatnonzero(closed))
    if len(rows):
        z = -k2[rows] * delta2[cols]
        out[rows, cols] = _series_branch(z, _series_scale(k2, R)[rows], r2[cols], delta3[cols], r_r_delta[cols])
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
