"""The profile chi2 in the signed kappa2, its minimum and its interval.

One or several profiles ("blocks", one per seed) share ``kappa2``; each has
its own usable shells, whitening and radial spread.  The amplitudes are
linear and are profiled out analytically, either one per block
(``shared_amplitude=False``) or one for all blocks.  A single run is the
one-block case, so per-run and ensemble fits share this code.

Search
------
The profile chi2 has several local minima once ``kappa r_out > pi``, so it is
first evaluated on a grid uniform in the signed ``kappa = sign(kappa2)
sqrt|kappa2|`` with step ``grid_step / r_out`` (default 0.1 rad of phase
across the system), then refined between the neighbours of the best grid
point in two vectorised passes (33 and 17 points, one basis call each) and a
final parabola.  ``kappa2 = 0`` (the classical
model) is on the grid, so ``chi2_screened <= chi2_classical``.  The default
search range is ``|kappa| <= pi / (2 h)`` with ``h`` the median shell spacing
(:data:`DEFAULT_KAPPA_MAX_FACTOR` = 0.5 of the Nyquist limit): a wavelength
shorter than four shells is not a resolved screening profile.

Interval
--------
``kappa2_lo, kappa2_hi`` bound the region where the profile chi2 is below
``chi2_min + scale2`` (the profile-likelihood Delta chi2 = 1 interval, in
units of the possibly inflated errors), on the hull of all grid points inside
it, so a second minimum that is almost as good widens the interval.  Mapped
to ``kappa = sqrt|kappa2|``; when the ``kappa2`` interval contains 0,
``kappa_lo = 0`` (asymmetric near kappa = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kappamap.fit.covariance import Whitener
from kappamap.models import screened_basis

__all__ = ["Block", "Problem", "shell_basis", "StackedDesign", "stacked_classical_design", "Search", "search_kappa",
           "kappa_interval", "default_bounds", "signed_kappa2", "DEFAULT_GRID_STEP", "DEFAULT_KAPPA_MAX_FACTOR"]

#: default search bound |kappa| <= factor * pi / (median shell spacing).
DEFAULT_KAPPA_MAX_FACTOR = 0.5
#: default grid step of the kappa search, in units of 1 / r_out (radians of phase).
DEFAULT_GRID_STEP = 0.1


def shell_basis(r: NDArray[np.float64], spread: NDArray[np.float64] | None,
                kappa2: NDArray[np.float64] | float, r_out: float) -> NDArray[np.float64]:
    """Screened basis averaged over each shell's radial spread (not whitened) [lj length].

    The shell value is ``(b(r - s) + b(r + s)) / 2``, which has the shell's first
    two moments of r and removes the curvature bias ``b'' s**2 / 2`` of a point
    evaluation; ``spread`` None or all 0 gives ``b(r)``.  ``kappa2 = 0`` is the
    classical basis.

    Parameters
    ----------
    r, spread : ndarray, shape (n,)
        Shell radii and radial spreads [lj length].
    kappa2 : float or ndarray, shape (m,)
        Signed kappa2 [lj length**-2].
    r_out : float
        Wall radius [lj length].

    Returns
    -------
    ndarray, shape (n,) for a scalar ``kappa2``, else (m, n)
    """
    r = np.asarray(r, dtype=float)
    k2 = np.atleast_1d(np.asarray(kappa2, dtype=float))
    two_point = spread is not None and bool(np.any(np.asarray(spread) > 0))
    q = np.concatenate([r - spread, r + spread]) if two_point else r
    with np.errstate(all="ignore"):
        raw = screened_basis(q[None, :], k2[:, None], r_out)
    n = len(r)
    if two_point:
        raw = 0.5 * (raw[:, :n] + raw[:, n:])
    return raw[0] if np.ndim(kappa2) == 0 else raw


@dataclass
class Block:
    """One profile's usable shells, whitened.

    ``x`` [lj length] shape (n,); ``spread`` [lj length] shape (n,); ``y`` the
    whitened shell means (dimensionless) shape (n,); ``whiten`` the whitener;
    ``nuisance`` None or the whitened shell values of extra linear terms that
    both models share (shape (n, k)), profiled out like the amplitude;
    ``random_effect`` None or ``(u, tau2)``: a term ``c u`` (``u`` whitened,
    shape (n,)) with a random coefficient of variance ``tau2``, i.e. the
    covariance ``I + tau2 u u^T`` in whitened units (:mod:`kappamap.fit.dilation`).
    """

    x: NDArray[np.float64]
    spread: NDArray[np.float64]
    y: NDArray[np.float64]
    whiten: Whitener
    nuisance: NDArray[np.float64] | None = None
    random_effect: tuple[NDArray[np.float64], float] | None = None

    def basis(self, kappa2: NDArray[np.float64] | float, r_out: float) -> NDArray[np.float64]:
        """Whitened shell basis (see :func:`shell_basis`), shape (m, n) for ``kappa2`` of shape (m,)."""
        return self.whiten(shell_basis(self.x, self.spread, kappa2, r_out))


@dataclass
class StackedDesign:
    """The classical design ``[b_classical(r), r]`` of every block, zero-padded to ``n_max`` shells.

    Shapes: ``valid`` (n_blocks, n_max) bool (real shells); ``design`` (n_blocks, n_max, 2)
    whitened [dimensionless]; ``y`` (n_blocks, n_max) whitened data; ``colour`` (n_blocks,
    n_max, n_max) the Cholesky factors ``L`` [lj length]; ``sem`` (n_blocks, n_max) standard
    errors [lj length] (1 in the padding).  Padded entries are zero, so batched linear
    algebra on them gives each block's own result.
    """

    valid: NDArray[np.bool_]
    design: NDArray[np.float64]
    y: NDArray[np.float64]
    colour: NDArray[np.float64]
    sem: NDArray[np.float64]


def stacked_classical_design(blocks: list[Block], r_out: float) -> StackedDesign:
    """:class:`StackedDesign` of ``blocks``: one basis call and one batched whitening for all.

    Parameters
    ----------
    blocks : list of Block
        Whitened seed profiles.
    r_out : float
        Wall radius [lj length].
    """
    sizes = np.array([len(b.x) for b in blocks])
    nb, n = len(blocks), int(sizes.max())
    valid = np.arange(n)[None, :] < sizes[:, None]
    raw = np.zeros((nb, 2, n))
    # (b(r - 0) + b(r + 0)) / 2 is b(r) exactly, so blocks without spread may share the two-point call
    raw[:, 0][valid] = shell_basis(np.concatenate([b.x for b in blocks]),
                                   np.concatenate([b.spread for b in blocks]), 0.0, r_out)
    raw[:, 1][valid] = np.concatenate([b.x for b in blocks])
    whiten, colour = np.zeros((nb, n, n)), np.zeros((nb, n, n))
    y, sem = np.zeros((nb, n)), np.ones((nb, n))
    for j, (b, m) in enumerate(zip(blocks, sizes)):
        whiten[j, :m, :m], colour[j, :m, :m] = b.whiten.matrices()
        y[j, :m], sem[j, :m] = b.y, b.whiten.sem
    return StackedDesign(valid=valid, design=np.matmul(raw, whiten).transpose(0, 2, 1), y=y, colour=colour,
                         sem=sem)


def _grid(s_lo: float, s_hi: float, n_grid: int) -> NDArray[np.float64]:
    grid = np.linspace(s_lo, s_hi, n_grid)
    return np.union1d(grid, [0.0]) if s_lo < 0 < s_hi else grid


@dataclass
class Problem:
    """Blocks sharing kappa2, wall radius ``r_out`` [lj length], and the amplitude model."""

    blocks: list[Block]
    r_out: float
    shared_amplitude: bool = False

    def __post_init__(self) -> None:
        # All blocks' model radii r - s, r + s in one padded array (n_blocks, 2 n_max), so each set of
        # kappa2 values is one basis call, and one linear map per block (n_blocks, 2 n_max, n_max) that
        # averages the two radii of a shell and whitens: a batched matrix product instead of a loop
        # over the blocks.  Padded entries have zero weight.
        self._sizes = [len(b.x) for b in self.blocks]
        n_max = max(self._sizes)
        nb = len(self.blocks)
        quad = np.full((nb, 2 * n_max), 0.5 * float(self.r_out))
        mix = np.zeros((nb, 2 * n_max, n_max))
        y = np.zeros((nb, n_max))
        for j, (blk, n) in enumerate(zip(self.blocks, self._sizes)):
            quad[j, :n], quad[j, n_max:n_max + n] = blk.x - blk.spread, blk.x + blk.spread
            w = blk.whiten(np.eye(n))  # row i: the whitened unit vector of shell i
            mix[j, :n, :n] = mix[j, n_max:n_max + n, :n] = 0.5 * w
            y[j, :n] = blk.y
        # nuisance terms: orthonormal whitened directions U per block; data and bases are used with
        # their U components removed (the nuisance coefficients profiled out exactly)
        k_max = max((0 if b.nuisance is None else np.atleast_2d(b.nuisance.T).shape[0]) for b in self.blocks)
        self._u = np.zeros((nb, n_max, k_max))
        self._n_nuisance = 0
        for j, (blk, n) in enumerate(zip(self.blocks, self._sizes)):
            if blk.nuisance is None:
                continue
            q, r = np.linalg.qr(np.asarray(blk.nuisance, dtype=float).reshape(n, -1))
            keep = np.abs(np.diag(r)) > 1e-12 * max(1.0, float(np.abs(r).max()))
            self._u[j, :n, :int(keep.sum())] = q[:, keep]
            self._n_nuisance += int(keep.sum())
            y[j] -= self._u[j] @ (self._u[j].T @ y[j])
        # random effects: whitened again for the covariance I + tau2 u u^T, by scaling the component
        # along the unit vector g = u / |u| by f = (1 + tau2 |u|^2)^-1/2 (data and every basis alike)
        self._g = np.zeros((nb, n_max))
        self._g_shrink = np.zeros(nb)  # 1 - f
        for j, (blk, n) in enumerate(zip(self.blocks, self._sizes)):
            if blk.random_effect is None:
                continue
            if blk.nuisance is not None:
                raise ValueError("a block cannot have both a free nuisance and a random effect")
            u, tau2 = np.asarray(blk.random_effect[0], dtype=float), float(blk.random_effect[1])
            norm2 = float(u @ u)
            if not (norm2 > 0 and tau2 > 0):
                continue
            self._g[j, :n] = u / math.sqrt(norm2)
            self._g_shrink[j] = 1.0 - 1.0 / math.sqrt(1.0 + tau2 * norm2)
            y[j] -= self._g_shrink[j] * self._g[j] * (self._g[j] @ y[j])
        self._has_random = bool(np.any(self._g_shrink > 0))
        self._quad, self._mix, self._y, self._n_max = quad.ravel(), mix, y, n_max

    @property
    def n_data(self) -> int:
        return int(sum(self._sizes))

    @property
    def n_amplitudes(self) -> int:
        return 1 if self.shared_amplitude else len(self.blocks)

    @property
    def n_nuisance(self) -> int:
        """Linear nuisance coefficients shared by both models (0 without nuisance terms)."""
        return self._n_nuisance

    def chi2_zero(self) -> float:
        """chi2 of the zero model (after the nuisance terms)."""
        return float(np.sum(self._y * self._y))

    def whitened_padded(self, kappa2: NDArray[np.float64]) -> NDArray[np.float64]:
        """Whitened shell bases of every block, padded: shape (n_blocks, m, n_max), for ``kappa2`` (m,).

        Entries beyond a block's shells are zero.
        """
        with np.errstate(all="ignore"):
            raw = screened_basis(self._quad[None, :], np.asarray(kappa2, dtype=float)[:, None], self.r_out)
        raw = raw.reshape(len(kappa2), len(self.blocks), 2 * self._n_max).transpose(1, 0, 2)
        out = np.matmul(raw, self._mix)
        if self._n_nuisance:
            out -= np.matmul(np.matmul(out, self._u), self._u.transpose(0, 2, 1))
        if self._has_random:
            along = np.einsum("bmn,bn->bm", out, self._g) * self._g_shrink[:, None]
            out -= along[:, :, None] * self._g[:, None, :]
        return out

    def bases(self, kappa2: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Whitened shell bases of every block, each of shape (m, n_block), for ``kappa2`` of shape (m,)."""
        padded = self.whitened_padded(np.atleast_1d(np.asarray(kappa2, dtype=float)))
        return [padded[j, :, :n] for j, n in enumerate(self._sizes)]

    def fit(self, kappa2: NDArray[np.float64] | float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Profile chi2 and best amplitudes at each ``kappa2`` (direct basis evaluation).

        Returns
        -------
        (ndarray, ndarray)
            chi2 of shape (m,) (inf where not finite) and amplitudes of shape
            (m, n_blocks) (the shared one repeated), for ``kappa2`` of shape (m,).
        """
        return self._profile(*self._products(kappa2))

    def fit_blocks(self, kappa2: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Each block's own profile chi2 at each ``kappa2``, shape (m, n_blocks), its amplitude free.

        Summed over the blocks this is :meth:`fit`'s chi2 with per-seed
        amplitudes; with a shared amplitude the blocks' chi2 do not separate
        (ValueError).
        """
        if self.shared_amplitude:
            raise ValueError("per-block chi2 needs one amplitude per block")
        return self.block_chi2(*self._products(kappa2))

    def block_chi2(self, sby: NDArray[np.float64], sbb: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each block's profile chi2 (own amplitude) from the products b.y and b.b, shape (m, n_blocks)."""
        with np.errstate(all="ignore"):
            gain = np.where(sbb > 0, sby * sby / np.where(sbb > 0, sbb, 1.0), 0.0)
        chi2 = np.sum(self._y * self._y, axis=1)[None, :] - gain
        return np.where(np.isfinite(chi2), chi2, np.inf)

    def _products(self, kappa2: NDArray[np.float64] | float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-block products b.y and b.b of the whitened bases at ``kappa2`` (m,), each shape (m, n_blocks)."""
        B = self.whitened_padded(np.atleast_1d(np.asarray(kappa2, dtype=float)))  # (n_blocks, m, n_max)
        return np.einsum("bmn,bn->mb", B, self._y), np.einsum("bmn,bmn->mb", B, B)

    def fit_grid(self, s_lo: float, s_hi: float, n_grid: int) -> NDArray[np.float64]:
        """Profile chi2 on the global grid (:func:`_grid`), direct basis evaluation in one call."""
        return self.fit(signed_kappa2(_grid(s_lo, s_hi, n_grid)))[0]

    def _profile(self, sby: NDArray[np.float64], sbb: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """chi2 and amplitudes from the per-block products b.y and b.b, shape (m, n_blocks)."""
        m = sby.shape[0]
        chi2 = np.full(m, self.chi2_zero())
        with np.errstate(all="ignore"):
            if self.shared_amplitude:
                ty, tb = sby.sum(axis=1), sbb.sum(axis=1)
                ok = tb > 0
                amp = np.where(ok, ty / np.where(ok, tb, 1.0), 0.0)
                chi2 -= np.where(ok, ty * amp, 0.0)
                amps = np.repeat(amp[:, None], len(self.blocks), axis=1)
            else:
                ok = sbb > 0
                amps = np.where(ok, sby / np.where(ok, sbb, 1.0), 0.0)
                chi2 -= np.sum(np.where(ok, sby * amps, 0.0), axis=1)
        return np.where(np.isfinite(chi2), chi2, np.inf), amps

    def chi2_at(self, kappa2: float) -> float:
        return float(self.fit(np.array([kappa2]))[0][0])


def signed_kappa2(s: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    """kappa2 from the signed kappa ``s``: ``s |s|``."""
    return s * np.abs(s)


def default_bounds(radii: list[NDArray[np.float64]]) -> tuple[float, float]:
    """Default search range of the signed kappa2 [lj length**-2] from the shell spacing."""
    spacings = np.concatenate([np.diff(x) for x in radii if len(x) > 1] or [np.array([1.0])])
    h = float(np.median(spacings))
    kmax = DEFAULT_KAPPA_MAX_FACTOR * math.pi / (h if h > 0 else 1.0)
    return -kmax**2, kmax**2


@dataclass
class Search:
    """Outcome of :func:`search_kappa`: the grid (signed kappa), its chi2, the best point."""

    grid: NDArray[np.float64]
    chi2_grid: NDArray[np.float64]
    s_best: float
    chi2_best: float
    chi2_classical: float
    step: float
    at_bound: bool
    #: each block's own profile chi2 on the grid, shape (n_grid, n_blocks); None with a shared amplitude or one block
    chi2_grid_blocks: NDArray[np.float64] | None = None


def search_kappa(problem: Problem, bounds: tuple[float, float], grid_step: float) -> Search:
    """Global grid search in signed kappa, then a bounded refinement.

    Parameters
    ----------
    problem : Problem
    bounds : (float, float)
        Search range of the signed kappa2 [lj length**-2], lo <= hi.
    grid_step : float
        Grid step in signed kappa times r_out [dimensionless].
    """
    lo2, hi2 = bounds
    s_lo = -math.sqrt(-lo2) if lo2 < 0 else math.sqrt(lo2)
    s_hi = math.sqrt(hi2) if hi2 > 0 else -math.sqrt(-hi2)
    ds = grid_step / problem.r_out
    n_grid = max(3, int(math.ceil((s_hi - s_lo) / ds)) + 1)
    grid = _grid(s_lo, s_hi, n_grid)
    if problem.shared_amplitude or len(problem.blocks) < 2:
        chi2_grid, chi2_grid_blocks = problem.fit_grid(s_lo, s_hi, n_grid), None
    else:  # the blocks' own chi2 come from the same products (no further basis call)
        sby, sbb = problem._products(signed_kappa2(grid))
        chi2_grid = problem._profile(sby, sbb)[0]
        chi2_grid_blocks = problem.block_chi2(sby, sbb)
    zero = np.flatnonzero(grid == 0.0)
    chi2_c = float(chi2_grid[zero[0]]) if len(zero) else problem.chi2_at(0.0)
    i = int(np.argmin(chi2_grid))
    s_best, chi2_best = float(grid[i]), float(chi2_grid[i])
    a_lo, a_hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    if a_hi > a_lo:
        s_opt, chi2_opt = _zoom_minimum(problem, float(a_lo), float(a_hi))
        if chi2_opt < chi2_best:
            s_best, chi2_best = s_opt, chi2_opt
    if chi2_c <= chi2_best and s_lo <= 0 <= s_hi:
        s_best, chi2_best = 0.0, chi2_c  # kappa2 = 0 is in the family
    at_bound = bool(s_best <= grid[0] + 1e-3 * ds or s_best >= grid[-1] - 1e-3 * ds)
    return Search(grid=grid, chi2_grid=chi2_grid, s_best=s_best, chi2_best=min(chi2_best, chi2_c),
                  chi2_classical=chi2_c, step=ds, at_bound=at_bound, chi2_grid_blocks=chi2_grid_blocks)


#: points of the refinement's first pass over the bracket of the best grid point (one basis call),
#: and of its second pass over the bracket of the best of those (final spacing bracket / 256).
ZOOM_POINTS_COARSE = 33
ZOOM_POINTS_FINE = 17
#: points per end and pass of an interval end's bisection; both ends share one basis call per pass.
CROSSING_POINTS = 17
CROSSING_PASSES = 2


def _parabola_vertex(s: NDArray[np.float64], c: NDArray[np.float64], i: int) -> float | None:
    """Vertex of the parabola through points ``i - 1, i, i + 1`` when it is a minimum inside them."""
    if not (0 < i < len(s) - 1 and np.all(np.isfinite(c[i - 1:i + 2]))):
        return None
    x0, x1, x2 = s[i - 1:i + 2]
    y0, y1, y2 = c[i - 1:i + 2]
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    B = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / den
    if not A > 0:
        return None
    xv = float(-B / (2 * A))
    return xv if x0 <= xv <= x2 else None


def _zoom_minimum(problem: Problem, a: float, b: float) -> tuple[float, float]:
    """Minimum of the profile chi2 in signed kappa on [a, b] in two vectorised passes and a parabola.

    The first pass evaluates :data:`ZOOM_POINTS_COARSE` points on [a, b], the
    second :data:`ZOOM_POINTS_FINE` points between the neighbours of the best
    one (so the final spacing is (b - a) / 256, about 4e-4 / r_out); a parabola
    through the best three points gives the final estimate, kept only if it is
    better.  Three basis calls in all.
    """
    s = np.linspace(a, b, ZOOM_POINTS_COARSE)
    c = problem.fit(signed_kappa2(s))[0]
    i = int(np.argmin(c))
    a, b = float(s[max(i - 1, 0)]), float(s[min(i + 1, len(s) - 1)])
    s = np.linspace(a, b, ZOOM_POINTS_FINE)
    c = problem.fit(signed_kappa2(s))[0]
    i = int(np.argmin(c))
    best_s, best_c = float(s[i]), float(c[i])
    xv = _parabola_vertex(s, c, i)
    if xv is not None:
        cv = problem.chi2_at(float(signed_kappa2(xv)))
        if cv < best_c:
            best_s, best_c = xv, cv
    return best_s, best_c


def _zoom_crossings(problem: Problem, brackets: list[tuple[float, float]], thr: float) -> list[float]:
    """Where the profile chi2 crosses ``thr`` in each bracket ``(s_out, s_in)`` (chi2 above at s_out).

    Vectorised bisection of all brackets at once: each pass evaluates
    :data:`CROSSING_POINTS` points per bracket (s_out included) in one basis
    call and keeps the first sub-interval, walking inwards from ``s_out``,
    whose inner end is at or below ``thr``; :data:`CROSSING_PASSES` passes
    narrow a bracket 256-fold, and a linear interpolation in the last one gives
    the crossing.  A bracket that does not straddle ``thr`` (``s_out`` not
    above it, or no point at or below it) returns ``s_in``.
    """
    k = CROSSING_POINTS
    lo = np.array([b[0] for b in brackets], dtype=float)
    hi = np.array([b[1] for b in brackets], dtype=float)
    result = hi.copy()
    live = np.ones(len(brackets), dtype=bool)
    fa, fb = np.zeros(len(brackets)), np.zeros(len(brackets))
    for n_pass in range(CROSSING_PASSES):
        idx = np.flatnonzero(live)
        if not len(idx):
            break
        s = np.linspace(lo[idx], hi[idx], k, axis=1)  # (n_live, k), s[:, 0] = s_out
        f = problem.fit(signed_kappa2(s.ravel()))[0].reshape(s.shape) - thr
        for row, j in enumerate(idx):
            if n_pass == 0 and not f[row, 0] > 0:
                result[j], live[j] = hi[j], False
                continue
            below = np.flatnonzero(f[row] <= 0)
            if not len(below):
                result[j], live[j] = hi[j], False
                continue
            m = int(below[0])
            lo[j], hi[j], fa[j], fb[j] = s[row, m - 1], s[row, m], f[row, m - 1], f[row, m]
    for j in np.flatnonzero(live):
        result[j] = lo[j] + (hi[j] - lo[j]) * fa[j] / (fa[j] - fb[j]) if fa[j] != fb[j] else hi[j]
    return [float(v) for v in result]


def kappa_interval(problem: Problem, search: Search, delta_chi2: float
                   ) -> tuple[float, float, bool]:
    """Signed-kappa bounds of ``chi2 <= chi2_best + delta_chi2`` and whether a bound was hit.

    Returns
    -------
    (float, float, bool)
        ``s_lo, s_hi`` [lj length**-1, signed] and True if the interval reaches the search range.
    """
    grid, s_best = search.grid, search.s_best
    thr = search.chi2_best + delta_chi2
    inside = np.nonzero(search.chi2_grid <= thr)[0]
    left_in = min(s_best, float(grid[inside[0]])) if len(inside) else s_best
    right_in = max(s_best, float(grid[inside[-1]])) if len(inside) else s_best

    at_bound = False
    below, above = grid[grid < left_in], grid[grid > right_in]
    brackets = []
    if len(below):
        brackets.append((float(below[-1]), left_in))
    if len(above):
        brackets.append((float(above[0]), right_in))
    ends = _zoom_crossings(problem, brackets, thr) if brackets else []
    if len(below):
        s_l = ends.pop(0)
    else:
        s_l, at_bound = left_in, True
    if len(above):
        s_r = ends.pop(0)
    else:
        s_r, at_bound = right_in, True
    return s_l, s_r, at_bound
