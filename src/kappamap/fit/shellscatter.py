"""Per-shell error scale of a joint fit, from the seeds' own scatter.

Why
---
The within-run error model (:mod:`kappamap.shellnoise`) was calibrated on the
seed scatter of one system size and protocol (N = 4000, damped MD;
docs/error-model.md).  Elsewhere some shells scatter from seed to seed more
than their stated errors allow: at N = 2000 (FIRE, k_n = 2e5, phi = 0.70) the
three fitted shells next to the excluded wall layer of 2 of 8 seeds deviate
by 7-12 stated sigma, and sign patterns of such deviations, added up by a
joint fit, look like a common screening signal.  A point with several seeds
measures that scatter itself, shell by shell, and this module turns it into
a variance factor for each shell.

The estimate
------------
Each seed ``i`` is fitted alone with its classical amplitude and a
homogeneous dilation, ``a_i b_classical(r) + c_i r`` under its covariance
``C_i``.  Its residual, divided by ``a_i``, is ``u_i`` with the stated
standard error ``t_ik = sem_ik / a_i`` in shell ``k``.  A common signal
(screening, the same in every seed up to the seed's amplitude) is the same in
every ``u_i`` and cancels in the spread about the weighted mean ``u_bar_k``:

    Q_k = sum_i w_ik (u_ik - u_bar_k)**2,  w_ik = 1 / t_ik**2,

whose expectation under the stated errors is
``E_k = sum_i V_ik - sum_i w_ik V_ik / sum_i w_ik`` with
``V_ik = [L_i (I - P_i) L_i^T]_kk / sem_ik**2`` (``P_i`` the hat matrix of the
seed's own fit; exact for fixed amplitudes).  ``rho_k = Q_k / E_k`` is 1 for
correct errors, with ``nu_k = n_k - 1`` degrees of freedom.

The factor never goes below 1, so the stated errors are a floor:

    s_k = max(1, (prior_dof + nu_k rho_k) / (prior_dof + nu_k)),

the posterior mean of the variance scale under a scaled inverse chi-square
prior centred on 1 with ``prior_dof`` degrees of freedom.  The default is
``prior_dof = 0``: the measured ratio as it is.  A prior of the error model's
own accuracy where it was validated (about 30 % in variance, 26 degrees of
freedom) was tried and rejected: on the seed scatter of the size study's
N = 2000 points it left 16 of 96 joint nulls screened (4 of 96 with 0),
because the error model is not that accurate at a size and protocol it was
not calibrated on.  With 3 seeds, a shell whose stated errors are right has
its variance inflated by 1.37 on average (the mean of
``max(1, chi2_2 / 2)``): the price of not trusting the error model where it
was not checked (docs/error-model.md gives the measured power).

The covariance of seed ``i`` becomes ``S^1/2 C_i S^1/2`` (correlations kept).
Shells are matched between seeds by radius (the seeds' shell grids may
differ).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from kappamap.fit.covariance import Whitener
from kappamap.fit.search import Block, stacked_classical_design

__all__ = ["ShellScatter", "shell_scatter", "with_shell_scale", "MIN_SEEDS_SHELL_SCATTER",
           "SHELL_SCATTER_PRIOR_DOF"]

#: fewest fitted seeds from which a shell's scatter is measured.
MIN_SEEDS_SHELL_SCATTER = 3
#: degrees of freedom of the prior on the error model's variance scale (0: the seeds' ratio as measured).
SHELL_SCATTER_PRIOR_DOF = 0.0


@dataclass(frozen=True)
class ShellScatter:
    """Seed scatter of the shell means of a point, and the variance factors it implies.

    Attributes
    ----------
    r : tuple of float
        Radius of each matched shell (the mean over seeds) [lj length].
    ratio : tuple of float
        Observed over expected between-seed scatter, ``rho_k`` [dimensionless]; NaN
        where fewer than :data:`MIN_SEEDS_SHELL_SCATTER` seeds have the shell.
    dof : tuple of int
        Degrees of freedom ``n_k - 1`` of each ratio.
    scale : tuple of float
        Variance factor ``s_k >= 1`` applied to the shell in every seed [dimensionless].
    per_block : tuple of ndarray
        The factor of each block's shells, shape (n_block,) each.
    note : str
        Why no amplitude normalisation was used, or empty.
    """

    r: tuple[float, ...]
    ratio: tuple[float, ...]
    dof: tuple[int, ...]
    scale: tuple[float, ...]
    per_block: tuple[NDArray[np.float64], ...]
    note: str = ""

    @property
    def max_scale(self) -> float:
        """Largest variance factor [dimensionless] (1 when nothing was inflated)."""
        return float(max(self.scale, default=1.0))


def _match_shells(xs: Sequence[NDArray[np.float64]]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Cluster index of every shell, blocks concatenated (clusters split where radii are more than half a
    spacing apart), and the clusters' mean radii."""
    spacings = np.concatenate([np.diff(x) for x in xs if len(x) > 1])
    h = float(np.median(spacings)) if spacings.size else 1.0
    flat = np.concatenate(xs)
    order = np.argsort(flat, kind="stable")
    cluster = np.empty(flat.size, dtype=np.int64)
    cluster[order] = np.concatenate([[0], np.cumsum(np.diff(flat[order]) > 0.5 * h)])
    centres = np.bincount(cluster, weights=flat) / np.bincount(cluster)
    return cluster, centres


def _colour(w: Whitener, v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of the whitening: ``L v`` for whitened ``v`` of shape (n,) or (n, k) [lj length]."""
    return w.sem[:, None] * v if w.chol is None and v.ndim == 2 else (w.sem * v if w.chol is None else w.chol @ v)


def shell_scatter(blocks: Sequence[Block], r_out: float,
                  prior_dof: float = SHELL_SCATTER_PRIOR_DOF) -> ShellScatter:
    """Variance factor of every shell from the between-seed scatter of a point's seeds.

    Parameters
    ----------
    blocks : sequence of Block
        The point's whitened seed profiles (before any random effect).
    r_out : float
        Wall radius of the classical basis [lj length].
    prior_dof : float
        Degrees of freedom of the prior centred on the stated errors (>= 0;
        0 takes the measured ratio as it is).

    Returns
    -------
    ShellScatter
        Factors of 1 for shells held by fewer than
        :data:`MIN_SEEDS_SHELL_SCATTER` seeds and for a singular seed design.
    """
    cluster, centres = _match_shells([b.x for b in blocks])
    sizes = [len(b.x) for b in blocks]
    starts = np.cumsum([0, *sizes])
    n_c = len(centres)
    # every seed's own fit at once: the blocks stacked and zero-padded (see StackedDesign)
    st = stacked_classical_design(list(blocks), r_out)
    q, r = np.linalg.qr(st.design)
    diag = np.abs(np.diagonal(r, axis1=1, axis2=2))
    if np.any(diag.min(axis=1) <= 1e-12 * np.maximum(1.0, np.abs(r).max(axis=(1, 2)))):
        ones = tuple(np.ones(n) for n in sizes)
        return ShellScatter(tuple(centres), (math.nan,) * n_c, (0,) * n_c, (1.0,) * n_c, ones,
                            "a seed's classical design is singular: no shell scatter estimated")
    qty = np.einsum("bnk,bn->bk", q, st.y)
    beta = np.linalg.solve(r, qty[:, :, None])[:, :, 0]
    resid_w = st.y - np.einsum("bnk,bk->bn", q, qty)
    # coloured residual and the diagonal of its covariance L (I - Q Q^T) L^T
    u_all = np.einsum("bij,bj->bi", st.colour, resid_w)
    lq = np.matmul(st.colour, q)
    cov_res = np.einsum("bij,bij->bi", st.colour, st.colour) - np.einsum("bik,bik->bi", lq, lq)
    t2_all = st.sem ** 2
    a = beta[:, 0]
    note = ""
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        note = "a seed's classical amplitude is not positive: residuals not normalised by amplitude"
        a = np.ones_like(a)
    # shells of all blocks in block order (the order of ``cluster``)
    u, t2, v = u_all[st.valid], t2_all[st.valid], (cov_res / t2_all)[st.valid]
    a_shell = np.repeat(a, sizes)
    w = a_shell ** 2 / t2  # 1 / (sem / a)^2
    count = np.bincount(cluster, minlength=n_c)
    with np.errstate(all="ignore"):
        ua = u / a_shell
        sw = np.bincount(cluster, weights=w, minlength=n_c)
        u_bar = np.bincount(cluster, weights=w * ua, minlength=n_c) / sw
        num = np.bincount(cluster, weights=w * (ua - u_bar[cluster]) ** 2, minlength=n_c)
        expected = np.bincount(cluster, weights=v, minlength=n_c) - np.bincount(
            cluster, weights=w * v, minlength=n_c) / sw
        ratio = np.where((count >= MIN_SEEDS_SHELL_SCATTER) & (expected > 0), num / expected, np.nan)
    dof = np.maximum(count - 1, 0)
    nu0 = max(0.0, float(prior_dof))
    with np.errstate(all="ignore"):
        post = (nu0 + dof * ratio) / (nu0 + dof)
    scale = np.where(np.isfinite(ratio), np.maximum(1.0, post), 1.0)
    per_block = tuple(scale[cluster[s:e]] for s, e in zip(starts[:-1], starts[1:]))
    return ShellScatter(tuple(float(c) for c in centres), tuple(float(x) for x in ratio),
                        tuple(int(d) for d in dof), tuple(float(s) for s in scale), per_block, note)


def with_shell_scale(blocks: Sequence[Block], per_block: Sequence[NDArray[np.float64]]) -> list[Block]:
    """The blocks with shell ``k``'s standard error times ``sqrt(s_k)`` (correlations kept).

    Parameters
    ----------
    blocks : sequence of Block
        Whitened seed profiles (without random effects).
    per_block : sequence of ndarray
        Variance factor of each block's shells, shape (n_block,) each (>= 1).

    Returns
    -------
    list of Block
        Blocks whose factors are all 1 are returned unchanged.
    """
    out = []
    for b, s in zip(blocks, per_block):
        s = np.asarray(s, dtype=float)
        if np.all(s == 1.0):
            out.append(b)
            continue
        f = np.sqrt(s)
        old = b.whiten
        if old.chol is None:
            new = Whitener(sem=old.sem * f)
        else:  # (F L)^-T = F^-1 L^-T: the inverse scaled, not recomputed
            m, _ = old.matrices()
            new = Whitener(sem=old.sem * f, chol=f[:, None] * old.chol, chol_inv_t=m / f[:, None])
        y = new(_colour(old, b.y))
        nuisance = None if b.nuisance is None else new(_colour(old, np.asarray(b.nuisance)).T).T
        out.append(replace(b, y=y, whiten=new, nuisance=nuisance))
    return out
