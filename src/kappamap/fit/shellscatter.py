"""Between-seed variance of each shell mean, as a random effect of a joint fit.

Why
---
The within-run error model (:mod:`kappamap.shellnoise`) was calibrated on the
seed scatter of one system size and protocol (N = 4000, damped MD;
docs/error-model.md).  Elsewhere some shells scatter from seed to seed more
than their stated errors allow: at N = 2000 (FIRE, k_n = 2e5, phi = 0.70,
+10 %) the three fitted shells next to the excluded wall layer of 2 of 8
seeds deviate by 7-12 stated sigma, and sign patterns of such deviations,
added up by a joint fit, look like a common screening signal.  There the
stated errors of one shell also differ between seeds by a factor of 50 (each
is read from that packing's own particles), and the seeds that claim the
smallest errors are the ones that deviate: the excess is a variance that
every packing has and that its own particles do not show.  So it is modelled
as an additive random effect per shell, as in a random-effects
meta-analysis, not as a factor on the stated errors.

The model
---------
When every seed's classical amplitude is positive at 3 standard errors,
each seed's shell means are divided by its amplitude ``a_i``, refitted (three
times) to the seeds' common shape, so ``u_ik = d_ik / a_i`` with the stated
variance ``v_ik = sem_ik**2 / a_i**2``: a common signal, classical or
screened, is the same in every ``u_i`` and is not counted as scatter.
Otherwise (weak or sign-scattered amplitudes: no signal to protect) ``u_ik``
is the residual of the seed's own classical fit, with
``v_ik = [L_i (I - P_i) L_i^T]_kk`` (``P_i`` its hat matrix), and ``note``
says so.  With ``u_ik = mu_k + eta_ik + e_ik``, ``eta_ik`` of variance
``tau2_k`` the same for every seed, the Paule-Mandel estimate of ``tau2_k``
solves

    Q_k(tau2) = sum_i w_ik (u_ik - u_bar_k)**2 = n_k - 1,
    w_ik = 1 / (v_ik + tau2),  u_bar_k = sum_i w_ik u_ik / sum_i w_ik,

and is 0 when ``Q_k(0) <= n_k - 1`` (Paule & Mandel 1982; it needs no
distributional assumption and, unlike DerSimonian-Laird, is not dominated
by the seed with the smallest stated error).  Seed ``i``'s covariance
becomes ``C_i + a_i**2 diag(tau2)`` (``a_i = 1`` without normalisation).  It
only ever adds variance, and ``tau2 = 0`` leaves the fit as it was.  Shells
are matched between seeds by radius (the seeds' shell grids may differ);
a shell held by fewer than :data:`MIN_SEEDS_SHELL_SCATTER` seeds gets none.
The between-seed dilation variance (:mod:`kappamap.fit.dilation`) is
estimated after this step, on the new covariances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from kappamap.fit.covariance import Whitener
from kappamap.fit.search import Block, shell_basis

__all__ = ["ShellScatter", "shell_scatter", "with_shell_variance", "MIN_SEEDS_SHELL_SCATTER"]

#: fewest fitted seeds from which a shell's between-seed variance is estimated.
MIN_SEEDS_SHELL_SCATTER = 3
#: refits of the seeds' amplitudes to their common shape.
_SHAPE_ITERATIONS = 3
#: bisection steps of the Paule-Mandel equation (in log tau2 over a bracket of about e^35: 2e-6 relative,
#: far below the sampling error of a variance from a few seeds).
_PM_STEPS = 24


@dataclass(frozen=True)
class ShellScatter:
    """Between-seed variance of every matched shell of a point's seeds.

    Attributes
    ----------
    r : tuple of float
        Radius of each matched shell (the mean over seeds) [lj length].
    tau2 : tuple of float
        Between-seed variance of each shell [lj length**2, per unit amplitude
        squared when ``normalised``]; 0 where there is no excess or too few seeds.
    n_seeds : tuple of int
        Seeds holding each shell.
    added : tuple of ndarray
        The variance added to each block's shells [lj length**2], shape (n_block,) each.
    max_scale : float
        Largest (stated + added) / stated variance of any seed's shell [dimensionless].
    normalised : bool
        Whether residuals were divided by the seeds' classical amplitudes.
    note : str
        Why they were not, or empty.
    """

    r: tuple[float, ...]
    tau2: tuple[float, ...]
    n_seeds: tuple[int, ...]
    added: tuple[NDArray[np.float64], ...]
    max_scale: float
    normalised: bool
    note: str = ""


def _match_shells(xs: Sequence[NDArray[np.float64]]) -> tuple[list[NDArray[np.int64]], NDArray[np.float64]]:
    """Cluster index of every block's shells (clusters split where radii are more than half a spacing apart)."""
    spacings = np.concatenate([np.diff(x) for x in xs if len(x) > 1])
    h = float(np.median(spacings)) if spacings.size else 1.0
    flat = np.concatenate(xs)
    order = np.argsort(flat, kind="stable")
    cluster = np.empty(flat.size, dtype=np.int64)
    cluster[order] = np.concatenate([[0], np.cumsum(np.diff(flat[order]) > 0.5 * h)])
    centres = np.array([flat[cluster == c].mean() for c in range(int(cluster.max()) + 1)])
    out, start = [], 0
    for x in xs:
        out.append(cluster[start:start + len(x)])
        start += len(x)
    return out, centres


def _colour(w: Whitener, v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of the whitening: ``L v`` for whitened ``v`` of shape (n,) or (n, k) [lj length]."""
    if w.chol is not None:
        return w.chol @ v
    return w.sem[:, None] * v if v.ndim == 2 else w.sem * v


def paule_mandel(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Paule-Mandel between-seed variance of each column.

    Parameters
    ----------
    u : ndarray, shape (n_seeds, n_shells)
        Values; NaN where a seed lacks the shell.
    v : ndarray, shape (n_seeds, n_shells)
        Their within-seed variances (> 0 where ``u`` is finite).

    Returns
    -------
    ndarray, shape (n_shells,)
        ``tau2 >= 0`` with ``Q(tau2) = n - 1``; 0 where ``Q(0) <= n - 1`` or fewer
        than :data:`MIN_SEEDS_SHELL_SCATTER` finite values.
    """
    ok = np.isfinite(u) & np.isfinite(v) & (v > 0)
    n = ok.sum(axis=0)
    uu, vv = np.where(ok, u, 0.0), np.where(ok, v, 1.0)
    okf = ok.astype(float)

    def q(t2: NDArray[np.float64]) -> NDArray[np.float64]:
        w = okf / (vv + t2)
        sw = w.sum(axis=0)
        mean = (w * uu).sum(axis=0) / np.where(sw > 0, sw, 1.0)
        return (w * (uu - mean) ** 2).sum(axis=0)

    target = np.maximum(n - 1, 0).astype(float)
    tau2 = np.zeros(u.shape[1])
    need = (n >= MIN_SEEDS_SHELL_SCATTER) & (q(np.zeros(u.shape[1])) > target)
    if not need.any():
        return tau2
    ok, uu, vv, target = ok[:, need], uu[:, need], vv[:, need], target[need]  # only the shells with excess
    okf = ok.astype(float)
    spread = np.where(ok, (uu - (uu * ok).sum(axis=0) / ok.sum(axis=0)) ** 2, 0.0).sum(axis=0)
    v_max = np.where(ok, vv, 0.0).max(axis=0)
    lo, hi = np.log(1e-12 * v_max), np.log(spread + v_max)
    for _ in range(_PM_STEPS):  # Q decreases in tau2: bisect in log tau2, all shells at once
        mid = 0.5 * (lo + hi)
        above = q(np.exp(mid)) > target
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    tau2[need] = np.exp(0.5 * (lo + hi))
    return tau2


def shell_scatter(blocks: Sequence[Block], r_out: float) -> ShellScatter:
    """Between-seed variance of every shell from the scatter of a point's seeds.

    Parameters
    ----------
    blocks : sequence of Block
        The point's whitened seed profiles (before any random effect).
    r_out : float
        Wall radius of the classical basis [lj length].

    Returns
    -------
    ShellScatter
        No added variance for a singular seed design (``note`` says so).
    """
    clusters, centres = _match_shells([b.x for b in blocks])
    n_c = len(centres)
    data = [_colour(b.whiten, b.y) for b in blocks]  # shell means [lj length]
    # one basis call for all seeds ((b(r - 0) + b(r + 0)) / 2 is b(r) exactly for shells without spread)
    raw = shell_basis(np.concatenate([b.x for b in blocks]), np.concatenate([b.spread for b in blocks]), 0.0, r_out)
    classical = [b.whiten(part) for b, part in zip(blocks, np.split(raw, np.cumsum([len(b.x) for b in blocks])[:-1]))]
    norms = np.array([float(g @ g) for g in classical])
    if not np.all(np.isfinite(norms) & (norms > 0)):
        zeros = tuple(np.zeros(len(b.x)) for b in blocks)
        return ShellScatter(tuple(float(c) for c in centres), (0.0,) * n_c, (0,) * n_c, zeros, 1.0, False,
                            "a seed's classical design is singular: no shell scatter estimated")
    a = np.array([float(g @ b.y) for g, b in zip(classical, blocks)]) / norms
    normalised = bool(np.all(a > 3.0 / np.sqrt(norms)))
    u = np.full((len(blocks), n_c), np.nan)
    v = np.full((len(blocks), n_c), np.nan)
    if normalised:
        # every seed = its amplitude times one common shape m (whatever it is: classical or screened);
        # the amplitudes are refitted to m, so that a seed's amplitude error does not leave a part of
        # a strong common signal in its residual
        flat_c = np.concatenate(clusters)
        flat_d = np.concatenate(data)
        flat_p = np.concatenate([b.whiten.sem ** -2 for b in blocks])  # precision of each shell mean
        owner = np.repeat(np.arange(len(blocks)), [len(b.x) for b in blocks])
        for _ in range(_SHAPE_ITERATIONS):
            w = a[owner] ** 2 * flat_p
            shape = (np.bincount(flat_c, weights=w * flat_d / a[owner], minlength=n_c)
                     / np.bincount(flat_c, weights=w, minlength=n_c))
            for j, (ci, b) in enumerate(zip(clusters, blocks)):
                g = b.whiten(shape[ci])
                a[j] = float(g @ b.y) / float(g @ g)
            if not np.all(a > 0):
                normalised = False
                break
    if normalised:
        for j, (ci, d, b) in enumerate(zip(clusters, data, blocks)):
            u[j, ci] = d / a[j]
            v[j, ci] = b.whiten.sem ** 2 / a[j] ** 2
        scale = a
        note = ""
    else:
        # the residual of each seed's own classical fit, with its variance under the stated errors
        for j, (ci, g, b) in enumerate(zip(clusters, classical, blocks)):
            unit = g / math.sqrt(norms[j])
            lc = _colour(b.whiten, np.eye(len(b.x)))
            lg = lc @ unit
            u[j, ci] = _colour(b.whiten, b.y - unit * (unit @ b.y))
            v[j, ci] = np.einsum("ij,ij->i", lc, lc) - lg * lg  # diag(L (I - g g^T) L^T)
        scale = np.ones(len(blocks))
        note = ("a seed's classical amplitude is not positive at 3 standard errors: shell residuals "
                "compared without normalising by amplitude")
    tau2 = paule_mandel(u, v)
    n_k = np.isfinite(u).sum(axis=0)
    added = tuple(scale[j] ** 2 * tau2[ci] for j, ci in enumerate(clusters))
    ratios = [1.0 + add / b.whiten.sem ** 2 for add, b in zip(added, blocks)]
    return ShellScatter(tuple(float(c) for c in centres), tuple(float(t) for t in tau2),
                        tuple(int(k) for k in n_k), added, float(max(float(r.max()) for r in ratios)),
                        normalised, note)


def with_shell_variance(blocks: Sequence[Block], added: Sequence[NDArray[np.float64]]) -> list[Block]:
    """The blocks with ``diag(added)`` added to each seed's covariance of its shell means.

    Parameters
    ----------
    blocks : sequence of Block
        Whitened seed profiles (without random effects).
    added : sequence of ndarray
        Variance added to each block's shells [lj length**2], shape (n_block,) each (>= 0).

    Returns
    -------
    list of Block
        Blocks with nothing added are returned unchanged.
    """
    out = list(blocks)
    changed = [j for j, add in enumerate(added) if np.any(np.asarray(add) > 0)]
    if not changed:
        return out
    # all new covariances at once, padded with the identity (its Cholesky factor and inverse stay
    # block-diagonal, so each block's part is its own)
    n_max = max(len(blocks[j].x) for j in changed)
    cov = np.tile(np.eye(n_max), (len(changed), 1, 1))
    for k, j in enumerate(changed):
        n = len(blocks[j].x)
        _, lc = blocks[j].whiten.matrices()
        cov[k, :n, :n] = lc @ lc.T + np.diag(np.asarray(added[j], dtype=float))
    chol = np.linalg.cholesky(cov)
    inv = np.linalg.inv(chol)
    for k, j in enumerate(changed):
        b, n = blocks[j], len(blocks[j].x)
        old = b.whiten
        new = Whitener(sem=np.sqrt(np.diagonal(cov[k])[:n]), chol=chol[k, :n, :n].copy(),
                       chol_inv_t=inv[k, :n, :n].T.copy())
        y = new(_colour(old, b.y))
        nuisance = None if b.nuisance is None else new(_colour(old, np.asarray(b.nuisance)).T).T
        out[j] = replace(b, y=y, whiten=new, nuisance=nuisance)
    return out
