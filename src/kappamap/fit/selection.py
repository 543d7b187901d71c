"""Which shells of a profile a fit may use.

A shell is usable when ``r``, ``d_r`` and ``d_r_sem`` are finite,
``d_r_sem > 0``, ``count >= min_count``, ``r > 0``, ``r_min <= r <= r_max``
and ``r < r_out``; with a covariance also its diagonal entry must be finite
and positive.  The usable shells are returned sorted by radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Shells", "select_shells", "MIN_SHELLS", "DEFAULT_MIN_COUNT"]

#: fewest usable shells of one profile (screened parameters + 1).
MIN_SHELLS = 3
#: default smallest particle count of a usable shell.
DEFAULT_MIN_COUNT = 10


@dataclass
class Shells:
    """The usable shells of one profile, sorted by radius.

    Attributes
    ----------
    r : ndarray, shape (n,)
        Radii [lj length].
    spread : ndarray, shape (n,)
        Radial spread of the particles in each shell [lj length] (0: point evaluation).
    d_r : ndarray, shape (n,)
        Shell means [lj length].
    sem : ndarray, shape (n,)
        Standard errors [lj length] (``sqrt(diag(cov))`` when a covariance is given).
    cov : ndarray, shape (n, n), or None
        Covariance of the shell means [lj length**2]; None: independent shells.
    """

    r: NDArray[np.float64]
    spread: NDArray[np.float64]
    d_r: NDArray[np.float64]
    sem: NDArray[np.float64]
    cov: NDArray[np.float64] | None

    def __len__(self) -> int:
        return len(self.r)


def select_shells(
    r: ArrayLike,
    d_r: ArrayLike,
    d_r_sem: ArrayLike,
    count: ArrayLike | None,
    r_out: float,
    r_min: float,
    r_max: float,
    min_count: int = DEFAULT_MIN_COUNT,
    cov: ArrayLike | None = None,
    r_spread: ArrayLike | None = None,
) -> tuple[Shells, str]:
    """The usable shells and, when fewer than :data:`MIN_SHELLS`, why.

    Parameters
    ----------
    r, d_r, d_r_sem : array_like, shape (n,)
        Shell radii [lj length], shell means [lj length], standard errors [lj length].
    count : array_like, shape (n,), or None
        Particles per shell (None: no count cut).
    r_out, r_min, r_max : float
        Wall radius and fitted range [lj length].
    min_count : int
        Smallest usable count.
    cov : array_like, shape (n, n), optional
        Covariance of the shell means [lj length**2]; NaN rows/columns mark unusable shells.
    r_spread : array_like, shape (n,), optional
        Radial spread per shell [lj length]; NaN is read as 0.

    Returns
    -------
    (Shells, str)
        The usable shells and an explanation (empty when there are at least
        :data:`MIN_SHELLS`).

    Raises
    ------
    ValueError
        If the arrays do not have matching shapes (a programming error, not bad data).
    """
    r = np.asarray(r, dtype=float).ravel()
    y = np.asarray(d_r, dtype=float).ravel()
    sem = np.asarray(d_r_sem, dtype=float).ravel()
    cnt = np.full(r.shape, np.inf) if count is None else np.asarray(count, dtype=float).ravel()
    spread = (np.zeros(r.shape) if r_spread is None
              else np.nan_to_num(np.asarray(r_spread, dtype=float).ravel(), nan=0.0))
    if not (r.shape == y.shape == sem.shape == cnt.shape == spread.shape):
        raise ValueError(f"r, d_r, d_r_sem, count, r_spread must have equal lengths, got "
                         f"{r.shape}, {y.shape}, {sem.shape}, {cnt.shape}, {spread.shape}")
    c = None
    if cov is not None:
        c = np.asarray(cov, dtype=float)
        if c.shape != (len(r), len(r)):
            raise ValueError(f"cov must have shape ({len(r)}, {len(r)}), got {c.shape}")
    with np.errstate(invalid="ignore"):
        good_sem = np.isfinite(sem) & (sem > 0)
        usable = (np.isfinite(r) & np.isfinite(y) & good_sem & (cnt >= min_count) & (r > 0)
                  & (r >= r_min) & (r <= r_max) & (r < r_out))
        if c is not None:
            diag = np.diag(c)
            usable &= np.isfinite(diag) & (diag > 0)
    idx = np.nonzero(usable)[0]
    idx = idx[np.argsort(r[idx], kind="stable")]
    sub_cov = None if c is None else c[np.ix_(idx, idx)]
    x = r[idx]
    shells = Shells(r=x, spread=np.clip(spread[idx], 0.0, 0.9 * x), d_r=y[idx],
                    sem=(sem[idx] if sub_cov is None else np.sqrt(np.diag(sub_cov))), cov=sub_cov)
    if len(idx) >= MIN_SHELLS:
        return shells, ""
    why = []
    if np.any(~good_sem):
        why.append(f"{int(np.count_nonzero(~good_sem))} with NaN/zero sem")
    if c is not None:
        with np.errstate(invalid="ignore"):
            bad_cov = ~(np.isfinite(np.diag(c)) & (np.diag(c) > 0))
        if bad_cov.any():
            why.append(f"{int(np.count_nonzero(bad_cov))} with NaN/zero covariance diagonal")
    if np.any(~np.isfinite(y)):
        why.append(f"{int(np.count_nonzero(~np.isfinite(y)))} with NaN d_r")
    if np.any(cnt < min_count):
        why.append(f"{int(np.count_nonzero(cnt < min_count))} with count < {min_count}")
    lo = r_min if math.isfinite(r_min) else float("nan")
    reason = (f"only {len(idx)} usable shells in [{lo:.4g}, {r_max:.4g}] (need >= {MIN_SHELLS})"
              + (f"; of {len(r)} shells: " + ", ".join(why) if why else ""))
    return shells, reason
