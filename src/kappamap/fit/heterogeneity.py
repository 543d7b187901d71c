"""Do the seeds of a point agree on kappa?  A likelihood-ratio test of one shared kappa.

A joint fit gives all seeds one ``kappa2`` (each its own amplitude).  If the
seeds respond in different ways (for example some packings rearrange under the
inflation and others do not), one kappa describes none of them, and a joint
"anomalous" call can come from the difference between kinds of response rather
than from a common screening.  The test compares the joint fit with the fit in
which every seed has its own ``kappa2``:

    Q = sum_b chi2_b(kappa2_joint) - sum_b min_kappa2 chi2_b(kappa2)

in units of the joint fit's errors (divided by ``error_scale**2``).  For seeds
that share one kappa2 and whose covariances are right, Q follows chi2 with
``n_seeds - 1`` degrees of freedom (asymptotically); the seeds' own minima are
taken on the joint search grid, refined by a parabola through each seed's
best grid point and its neighbours, so Q is never overstated by the search.  Its false-alarm rate on real-noise nulls is
measured by the calibration (``validation/``), not assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc

from kappamap.fit.search import Problem, Search, _parabola_vertex, signed_kappa2

__all__ = ["Heterogeneity", "kappa_heterogeneity", "P_SEEDS_DISAGREE"]

#: p-value of Q below which a joint screening call is "undetermined": the seeds disagree on kappa.
P_SEEDS_DISAGREE = 1e-3


@dataclass(frozen=True)
class Heterogeneity:
    """``q`` (dimensionless, in units of the joint errors), its degrees of freedom and p-value."""

    q: float
    dof: int
    p: float


def kappa_heterogeneity(problem: Problem, search: Search, scale2: float) -> Heterogeneity | None:
    """Likelihood-ratio test of one kappa2 for all blocks against one kappa2 per block.

    Parameters
    ----------
    problem : Problem
        The joint problem (per-block amplitudes).
    search : Search
        Its kappa search, with the blocks' grid chi2 (``chi2_grid_blocks``).
    scale2 : float
        The joint fit's error scale squared (>= 1) [dimensionless].

    Returns
    -------
    Heterogeneity or None
        None with a shared amplitude or fewer than two blocks.
    """
    if search.chi2_grid_blocks is None or len(problem.blocks) < 2:
        return None
    grid, per_block = search.grid, search.chi2_grid_blocks  # (m,), (m, n_blocks)
    best = np.argmin(per_block, axis=0)
    # each block's grid minimum refined by the vertex of its parabola (one basis call for all blocks)
    vertices = [_parabola_vertex(grid, per_block[:, b], int(i)) for b, i in enumerate(best)]
    s_eval = np.array([float(search.s_best)] + [v for v in vertices if v is not None])
    chi2_eval = problem.fit_blocks(signed_kappa2(s_eval))  # (1 + refined, n_blocks)
    at_joint = chi2_eval[0]
    own = np.minimum(per_block[best, np.arange(len(best))], at_joint)
    row = 1
    for b, v in enumerate(vertices):
        if v is not None:
            own[b] = min(own[b], chi2_eval[row, b])
            row += 1
    q = max(0.0, float(np.sum(at_joint) - np.sum(own))) / float(scale2)
    dof = len(problem.blocks) - 1
    p = float(chdtrc(dof, q)) if math.isfinite(q) else math.nan
    return Heterogeneity(q=q, dof=dof, p=p)
