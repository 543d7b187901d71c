"""Whitening of shell means by their covariance (generalised least squares).

With the covariance ``C`` of the usable shell means and its Cholesky factor
``C = L L^T``, the generalised least-squares chi2 of a model ``m`` is
``|L^{-1} (y - m)|^2``: every vector (data and basis) is whitened once by
``L^{-1}`` and the fit is then ordinary least squares.  Without a covariance
``L = diag(d_r_sem)`` (independent shells).

Regularisation (explicit, recorded)
-----------------------------------
A covariance estimated from data can be singular or slightly indefinite.  We
regularise the *correlation* matrix ``rho = D^{-1/2} C D^{-1/2}`` (``D`` its
diagonal), so the rule does not depend on units or on the steep fall of the
errors with r: its eigenvalues are raised to at least
``cov_eigen_floor * (largest eigenvalue)`` (default
:data:`COV_EIGEN_FLOOR` = 1e-3, condition number <= 1e3), the matrix is
rebuilt and rescaled to unit diagonal, and ``C`` is rebuilt with the
original variances.  The per-shell standard errors are therefore never
changed; only nearly degenerate combinations of shells lose weight.
Non-finite off-diagonal entries between usable shells are set to 0.  Every
such step is written into the returned note, which the fit records in
``FitResult.cov_regularisation``.  If the Cholesky factorisation still fails
the fit falls back to the diagonal and says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky

__all__ = ["Whitener", "regularise_covariance", "make_whitener", "make_whiteners", "COV_EIGEN_FLOOR"]

#: smallest eigenvalue of the shell correlation matrix, relative to its largest.
COV_EIGEN_FLOOR = 1e-3


@dataclass
class Whitener:
    """Maps vectors over the usable shells to whitened ones.

    Attributes
    ----------
    sem : ndarray, shape (n,)
        Standard errors [lj length] (diagonal case).
    chol : ndarray, shape (n, n), or None
        Lower Cholesky factor of the covariance [lj length] (full case).
    """

    sem: NDArray[np.float64]
    chol: NDArray[np.float64] | None = None
    chol_inv_t: NDArray[np.float64] | None = field(default=None, repr=False, compare=False)
    """``L^-T`` when the caller has it already (computed here otherwise)."""

    def __post_init__(self) -> None:
        # L^-1 once (n is a few tens): whitening many basis vectors is then one matrix product.
        # (numpy's inv, not scipy's solve_triangular: the latter is slow with a threaded BLAS
        # on a loaded machine, ~20 ms for n = 25)
        if self.chol is None:
            self._inv_t = None
        else:
            self._inv_t = np.linalg.inv(self.chol).T if self.chol_inv_t is None else self.chol_inv_t

    def matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(M, L)``, both (n, n): whitening is ``v @ M`` [1 / lj length], colouring ``L @ v`` [lj length].

        ``M = L^-T``; in the diagonal case ``M = diag(1 / sem)``, ``L = diag(sem)``.
        """
        if self._inv_t is None:
            return np.diag(1.0 / self.sem), np.diag(self.sem)
        assert self.chol is not None
        return self._inv_t, self.chol

    def __call__(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Whiten ``v`` of shape (..., n) [lj length] -> (..., n) [dimensionless]."""
        if self._inv_t is None:
            return v / self.sem
        return v @ self._inv_t


def regularise_covariance(cov: NDArray[np.float64],
                          eigen_floor: float = COV_EIGEN_FLOOR) -> tuple[NDArray[np.float64], str]:
    """Symmetric, positive definite version of ``cov`` and a note of what was changed.

    Parameters
    ----------
    cov : ndarray, shape (n, n)
        Covariance of the usable shell means [lj length**2]; finite positive diagonal.
    eigen_floor : float
        Smallest correlation eigenvalue relative to the largest (dimensionless, > 0).

    Returns
    -------
    (ndarray, str)
        The regularised covariance, shape (n, n) [lj length**2], with the
        original diagonal, and the note (empty when nothing was changed).
    """
    notes = []
    c = np.array(cov, dtype=float)
    bad = ~np.isfinite(c)
    if bad.any():
        c[bad] = 0.0
        notes.append(f"{int(bad.sum()) // 2 or int(bad.sum())} non-finite covariances set to 0")
    c = 0.5 * (c + c.T)
    sd = np.sqrt(np.diag(c))
    rho = c / np.outer(sd, sd)
    w, v = np.linalg.eigh(rho)
    floor = eigen_floor * float(w[-1])
    raised = int(np.count_nonzero(w < floor))
    if raised:
        w = np.maximum(w, floor)
        rho = (v * w) @ v.T
        d = np.sqrt(np.diag(rho))
        rho = rho / np.outer(d, d)
        notes.append(f"correlation eigenvalues floored at {eigen_floor:g} x largest "
                     f"({raised} of {len(w)} raised)")
    return rho * np.outer(sd, sd), "; ".join(notes)


def make_whitener(sem: NDArray[np.float64], cov: NDArray[np.float64] | None,
                  eigen_floor: float = COV_EIGEN_FLOOR) -> tuple[Whitener, str, str]:
    """Whitener for the usable shells.

    Parameters
    ----------
    sem : ndarray, shape (n,)
        Standard errors [lj length] (used when ``cov`` is None or unusable).
    cov : ndarray, shape (n, n), or None
        Covariance [lj length**2].
    eigen_floor : float
        See :func:`regularise_covariance`.

    Returns
    -------
    (Whitener, str, str)
        The whitener, ``"full"`` or ``"diagonal"``, and the regularisation note.
    """
    if cov is None:
        return Whitener(sem=sem), "diagonal", ""
    reg, note = regularise_covariance(cov, eigen_floor)
    try:
        chol = cholesky(reg, lower=True, check_finite=True)
    except (np.linalg.LinAlgError, ValueError) as err:
        return (Whitener(sem=np.sqrt(np.diag(reg))), "diagonal",
                "; ".join(filter(None, [note, f"Cholesky failed ({err}): diagonal used"])))
    return Whitener(sem=np.sqrt(np.diag(reg)), chol=chol), "full", note


def make_whiteners(sems: Sequence[NDArray[np.float64]], covs: Sequence[NDArray[np.float64] | None],
                   eigen_floor: float = COV_EIGEN_FLOOR) -> list[tuple[Whitener, str, str]]:
    """:func:`make_whitener` of several profiles (the seeds of a point) at once.

    The same results (to rounding), with the eigendecompositions, Cholesky
    factorisations and inverses batched over the profiles with the same number
    of shells and a finite covariance that needs no regularisation; any other
    profile goes through :func:`make_whitener`.

    Parameters
    ----------
    sems : sequence of ndarray, shape (n_i,)
        Standard errors [lj length].
    covs : sequence of ndarray, shape (n_i, n_i), or None
        Covariances [lj length**2].
    eigen_floor : float
        See :func:`regularise_covariance`.

    Returns
    -------
    list of (Whitener, str, str)
        As :func:`make_whitener`, one per profile.
    """
    out: list[tuple[Whitener, str, str] | None] = [None] * len(sems)
    by_size: dict[int, list[int]] = {}
    for i, cov in enumerate(covs):
        if cov is None or not np.all(np.isfinite(cov)):
            out[i] = make_whitener(sems[i], cov, eigen_floor)
        else:
            by_size.setdefault(len(cov), []).append(i)
    for idx in by_size.values():
        c = np.array([covs[i] for i in idx], dtype=float)
        c = 0.5 * (c + c.transpose(0, 2, 1))
        sd = np.sqrt(np.diagonal(c, axis1=1, axis2=2))
        outer = sd[:, :, None] * sd[:, None, :]
        rho = c / outer
        w = np.linalg.eigvalsh(rho)
        plain = np.all(w >= eigen_floor * w[:, -1:], axis=1)  # nothing to raise
        reg = rho * outer
        chol = None
        if plain.all():
            try:
                chol = np.linalg.cholesky(reg)
            except np.linalg.LinAlgError:
                chol = None
        if chol is None:  # some profile needs the regularisation or fails: one by one, with the notes
            for i in idx:
                out[i] = make_whitener(sems[i], covs[i], eigen_floor)
            continue
        inv_t = np.linalg.inv(chol).transpose(0, 2, 1)
        sem = np.sqrt(np.diagonal(reg, axis1=1, axis2=2))
        for j, i in enumerate(idx):
            out[i] = (Whitener(sem=sem[j].copy(), chol=chol[j], chol_inv_t=inv_t[j]), "full", "")
    return [o for o in out if o is not None]
