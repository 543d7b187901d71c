"""The seed-to-seed scatter of a homogeneous dilation, as a random effect of a joint fit.

Why
---
Each packing's response contains a homogeneous dilation ``c r`` of its own (the
wall-contact layer, left out of the fit, gives a little differently in every
packing, so the field's zero is not exactly at ``r_out``).  The within-run error
model (:mod:`kappamap.shellnoise`) is built from one packing's angular
structure and cannot see a mode that is the same in every direction.  On the
seed scatter of real runs, this mode makes one seed's errors look 2-6 times too
small along ``c r`` (docs/error-model.md), and a joint fit of all seeds adds it
up into false "anomalous" calls.

The model
---------
Seed ``i`` has ``d_i = model_i + c_i r + noise_i``, ``noise_i`` with the stated
covariance ``C_i`` and ``c_i`` drawn from a normal law of variance ``tau2``
around a common mean (the common part is the point's physics and stays in the
models).  So each seed's covariance becomes ``C_i + tau2 r r^T``.  ``tau2`` is
estimated from the seeds themselves (DerSimonian & Laird 1986): each seed's
``c_i`` and its variance ``v_i`` come from a linear fit of
``a_i b_classical(r) + c_i r`` under ``C_i``, and

    tau2 = max(0, (Q - (k - 1)) / (sum w - sum w**2 / sum w)),
    Q = sum w (c_i - c_bar)**2,  w = 1 / v_i,  c_bar = sum w c_i / sum w,

with ``k`` fitted seeds.  A common screening signal moves ``c_bar``, not the
spread, so it is not taken as noise (only the spread of the seeds'
amplitudes, times the signal's projection on ``r``, is).  ``tau2 = 0`` leaves
the fit as it was; ``tau2 -> inf`` is the free per-seed nuisance of
``dilation_nuisance``.

In whitened units (``u = L^-1 r``) the covariance ``I + tau2 u u^T`` is
whitened again by scaling the component along ``u`` by
``f = (1 + tau2 |u|**2)**-1/2``: :class:`~kappamap.fit.search.Problem` applies
it to the data and to every basis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from kappamap.fit.search import Block, stacked_classical_design

__all__ = ["DilationScatter", "dilation_scatter", "with_dilation_variance", "MIN_SEEDS_DILATION"]

#: fewest fitted seeds from which the between-seed dilation variance is estimated.
MIN_SEEDS_DILATION = 3


@dataclass(frozen=True)
class DilationScatter:
    """Between-seed scatter of the homogeneous dilation of a point's seeds.

    Attributes
    ----------
    tau2 : float
        Estimated between-seed variance of the dilation strain ``c`` [dimensionless].
    q : float
        Cochran's Q of the seeds' ``c_i`` about their weighted mean [dimensionless];
        its expectation without extra scatter is ``n_seeds - 1``.
    n_seeds : int
        Seeds that entered the estimate.
    c : tuple of float
        Each seed's fitted dilation strain ``c_i`` [dimensionless].
    c_err : tuple of float
        Their standard errors from the stated covariance [dimensionless].
    """

    tau2: float
    q: float
    n_seeds: int
    c: tuple[float, ...]
    c_err: tuple[float, ...]


def dilation_scatter(blocks: Sequence[Block], r_out: float) -> DilationScatter:
    """DerSimonian-Laird estimate of the between-seed variance of a dilation ``c r``.

    Parameters
    ----------
    blocks : sequence of Block
        The point's whitened seed profiles.
    r_out : float
        Wall radius of the classical basis [lj length].

    Returns
    -------
    DilationScatter
        ``tau2 = 0`` when the seeds scatter no more than their stated errors,
        and NaN when a seed's design is singular.
    """
    st = stacked_classical_design(list(blocks), r_out)  # every seed's own fit at once
    gram = np.matmul(st.design.transpose(0, 2, 1), st.design)
    try:
        inv = np.linalg.inv(gram)
    except np.linalg.LinAlgError:
        return DilationScatter(math.nan, math.nan, len(blocks), (), ())
    beta = np.einsum("bij,bj->bi", inv, np.einsum("bnk,bn->bk", st.design, st.y))
    c, v = [float(x) for x in beta[:, 1]], [float(x) for x in inv[:, 1, 1]]
    c_arr, v_arr = np.asarray(c), np.asarray(v)
    if not (np.all(np.isfinite(c_arr)) and np.all(v_arr > 0)):
        return DilationScatter(math.nan, math.nan, len(blocks), tuple(c), tuple(np.sqrt(np.abs(v_arr))))
    w = 1.0 / v_arr
    c_bar = float(np.sum(w * c_arr) / np.sum(w))
    q = float(np.sum(w * (c_arr - c_bar) ** 2))
    denom = float(np.sum(w) - np.sum(w * w) / np.sum(w))
    tau2 = max(0.0, (q - (len(c) - 1)) / denom) if denom > 0 else 0.0
    return DilationScatter(tau2, q, len(c), tuple(c), tuple(np.sqrt(v_arr)))


def with_dilation_variance(blocks: Sequence[Block], tau2: float) -> list[Block]:
    """The blocks with ``tau2 r r^T`` added to each seed's covariance (as a random effect).

    Parameters
    ----------
    blocks : sequence of Block
        Whitened seed profiles (without nuisance terms).
    tau2 : float
        Variance of the dilation strain [dimensionless]; 0 or NaN returns the
        blocks unchanged.

    Returns
    -------
    list of Block
    """
    if not (math.isfinite(tau2) and tau2 > 0):
        return list(blocks)
    return [replace(b, random_effect=(b.whiten(b.x), float(tau2))) for b in blocks]
