"""Covariance of the shell means of a radial displacement profile, from one run.

The problem
-----------
A shell mean ``m_k = (1/N_k) sum_i d_i`` is one number per packing; its error
is its scatter from one packing to the next.  The independent-particle error
``s_k / sqrt(N_k)`` is wrong for a packing in two ways: the particles tile the
shell almost evenly (so the angular structure of the field, which dominates
``s_k``, nearly cancels in the mean), and the field is correlated over
distances comparable with the shell radius (so a shell mean also fluctuates
with the large-scale field, and neighbouring shells fluctuate together).

The estimator (``ERROR_MODEL``)
-------------------------------
*Variance.*  ``var_k = g(x_k) s_k**2 / N_k`` with ``x_k = r_mean_k / r_out``
and ``g(x) = exp(c0 + c1 x)`` (``DEFAULT_CORRECTION``): the
independent-particle variance times a smooth factor of the radius, fitted by
maximum likelihood on the seed-to-seed scatter of real runs and validated
out of fold (``validation/seed_scatter.py``; ``docs/error-model.md`` has the
table).  ``g`` is about 0.5 near the centre and 0.9 at the wall exclusion.

*Why a factor is needed.*  The shell mean is the ``l = 0`` spherical-harmonic
coefficient of the radial field, ``m = a_00 / sqrt(4 pi)``.  For a
statistically isotropic field with a flat low-l spectrum its variance would
follow from the other low-order coefficients measured on the same shell::

    var_k = (1 / N_k) * mean_j  a_j**2 / [(X^T X)^-1]_jj        (l_min <= l <= l_max)

(``X``: design matrix of the shell's least-squares harmonic fit with a radial
slope column; the normalisation makes it exact for independent particles with
any placement).  This low-l spectrum estimator is computed too
(``base="spectral"``, ``var_spectral``), but in these packings the ``l = 0``
mode is suppressed: the shell mean is the flux of the displacement through the
sphere, which only the compressive part of the fluctuation field carries,
while ``l >= 1`` also gets the (larger) transverse part.  Measured, the seed
variance is 0.36-0.82 of the spectrum estimate and 0.43-1.1 of the
independent-particle one, so neither passes without a factor; with the factor
the independent base predicts the seed scatter slightly better out of fold.

*Covariance between shells.*  Two shells share their harmonics, so the
products of their normalised coefficients (degrees ``l_min..l_max``) give the
correlation of their fluctuations (a sum of outer products, positive
semi-definite).  It overstates the seed correlation of neighbouring shell means
(0.44 against 0.25, pooled), so it is shrunk further (``CORRELATION_SHRINKAGE``).

Regularisation
--------------
The correlation matrix ``R`` of the shells is shrunk towards the identity,
``R_s = (1 - lam) R + lam I``, with the Schaefer-Strimmer (2005) estimate of
``lam`` from the spread of the products of the coefficients, raised if needed
so that the smallest eigenvalue of ``R_s`` is at least ``MIN_EIGENVALUE``.
The covariance is ``D^(1/2) R_s D^(1/2)`` with ``D`` the per-shell variances.

Fallbacks (never an exception, always a reason)
-----------------------------------------------
A shell with too few particles for the first used degree (fewer than
``MIN_PARTICLES_PER_MODE`` per fitted coefficient) has no harmonic
coefficients: it gets no correlation with the other shells, and (spectral
base) the independent-particle variance scaled by the median ratio (estimated
/ independent) of the shells that could be estimated.  Flag
``method = FALLBACK_SCALED``; if no shell could be estimated the spectral base
keeps the independent variance (``FALLBACK_INDEPENDENT``).  Shells with fewer than 2
particles, or NaN data, are unusable (NaN row and column).

All lengths in lj length; variances in lj length**2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.special import sph_harm_y

__all__ = [
    "ERROR_MODEL",
    "DEFAULT_L_MIN",
    "DEFAULT_L_MAX",
    "MIN_PARTICLES_PER_MODE",
    "MIN_EIGENVALUE",
    "METHOD_SPECTRAL",
    "METHOD_FALLBACK_SCALED",
    "METHOD_FALLBACK_INDEPENDENT",
    "METHOD_UNUSABLE",
    "METHOD_MEANINGS",
    "ShellCovariance",
    "real_harmonics",
    "shell_coefficients",
    "shell_covariance",
    "shrink_correlation",
    "seed_covariance",
    "variance_factor",
    "DEFAULT_BASE",
    "DEFAULT_CORRECTION",
    "SPECTRAL_CORRECTION",
    "CORRELATION_SHRINKAGE",
]

#: Name and version of the estimator, stored in every profile (attribute ``error_model``).
ERROR_MODEL = ("shellnoise-v1: independent-particle variance x g(r_mean/r_out), "
               "correlations from the low-l cross-spectrum, shrunk")
#: Lowest harmonic degree whose power estimates the shell-mean variance.
DEFAULT_L_MIN = 3
#: Highest harmonic degree used (fewer where a shell has too few particles).
DEFAULT_L_MAX = 6
#: Fewest particles per fitted coefficient of a shell's harmonic fit.
MIN_PARTICLES_PER_MODE = 3.0
#: Smallest eigenvalue of the shrunk correlation matrix (keeps the covariance invertible).
MIN_EIGENVALUE = 0.05

#: Per-shell variance that the correction multiplies (chosen by the out-of-fold
#: likelihood of validation/seed_scatter.py, see docs/error-model.md).
DEFAULT_BASE = "independent"
#: Coefficients of log g(x), x = r_mean / r_out, for the independent-particle base:
#: maximum likelihood on the seed scatter of 12 points x 8 seeds (N = 4000, wall
#: exclusion 1.4), validated out of fold (validation/results/seed_scatter.json).
DEFAULT_CORRECTION: tuple[float, ...] | None = (-0.816, 0.824)
#: The same for the uncorrected low-l spectrum variance; the surrogates
#: (kappamap.surrogates) scale their sector-flipped shell means with it.
SPECTRAL_CORRECTION: tuple[float, ...] = (-1.015, 0.533)
#: Extra shrinkage of the shell correlations towards 0, on top of the
#: Schaefer-Strimmer one: the low-l cross-spectrum overstates the seed correlation
#: of neighbouring shell means (0.44 against 0.25), so it is scaled by 1 - 0.42.
CORRELATION_SHRINKAGE = 0.42


def variance_factor(x: NDArray[np.float64], correction: tuple[float, ...]) -> NDArray[np.float64]:
    """The variance factor ``g(x) = exp(sum_i c_i x**i)`` (dimensionless).

    Parameters
    ----------
    x : ndarray
        ``r_mean / r_out`` of each shell (dimensionless).
    correction : tuple of float
        The coefficients ``c_0, c_1, ...``.
    """
    x = np.asarray(x, dtype=float)
    return np.exp(np.polyval(np.asarray(correction, dtype=float)[::-1], x))


METHOD_SPECTRAL = 0
METHOD_FALLBACK_SCALED = 1
METHOD_FALLBACK_INDEPENDENT = 2
METHOD_UNUSABLE = 3
METHOD_MEANINGS = "spectral fallback_scaled_independent fallback_independent unusable"


def _mode_count(l_max: int) -> int:
    return (l_max + 1) ** 2


def real_harmonics(unit: NDArray[np.float64], l_max: int) -> NDArray[np.float64]:
    """Real spherical harmonics of degree 0..l_max, orthonormal on the unit sphere.

    Parameters
    ----------
    unit : ndarray, shape (n, 3)
        Unit vectors.
    l_max : int
        Highest degree (>= 0).

    Returns
    -------
    ndarray, shape (n, (l_max + 1)**2)
        Column ``l**2 + l + m`` holds ``Y_lm`` (m = -l..l);
        ``int Y_lm Y_l'm' dOmega = delta``.
    """
    u = np.asarray(unit, dtype=float)
    theta = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    phi = np.arctan2(u[:, 1], u[:, 0])
    out = np.empty((len(u), _mode_count(l_max)))
    for ell in range(l_max + 1):
        out[:, ell * ell + ell] = sph_harm_y(ell, 0, theta, phi).real
        for m in range(1, ell + 1):
            y = sph_harm_y(ell, m, theta, phi)
            out[:, ell * ell + ell + m] = math.sqrt(2.0) * y.real
            out[:, ell * ell + ell - m] = math.sqrt(2.0) * y.imag
    return out


def shell_coefficients(
    unit: NDArray[np.float64], dr: NDArray[np.float64], value: NDArray[np.float64], l_max: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares harmonic coefficients of one shell, normalised to the shell-mean scale.

    Fits ``value ~ sum_{l <= l_max} a_lm Y_lm(unit) + b dr`` (``dr`` the radial
    offset of each particle from the shell's mean radius) and returns every
    coefficient divided by the square root of its white-noise variance factor
    times ``N``: ``z_j = a_j / sqrt(N [(X^T X)^-1]_jj)``.  For independent
    particles of variance ``sigma**2`` every ``z_j**2`` has mean
    ``sigma**2 / N``, the variance of the plain shell mean.

    Parameters
    ----------
    unit : ndarray, shape (n, 3)
        Unit vectors of the particles (before inflation).
    dr : ndarray, shape (n,)
        Radial offsets from the shell's mean radius [lj length].
    value : ndarray, shape (n,)
        Radial displacements [lj length].
    l_max : int
        Highest degree fitted.

    Returns
    -------
    z : ndarray, shape ((l_max + 1)**2,)
        Normalised coefficients [lj length]; NaN if the fit is singular.
    degree : ndarray of int, shape ((l_max + 1)**2,)
        Degree ``l`` of each coefficient.
    """
    n = len(value)
    degree = np.repeat(np.arange(l_max + 1), 2 * np.arange(l_max + 1) + 1)
    X = np.column_stack([real_harmonics(unit, l_max), dr])
    # normal equations with einsum: small (<= 50 x 50) and free of BLAS threading, which
    # made a threaded QR 30x slower on a busy machine
    scale = np.sqrt(np.einsum("ij,ij->j", X, X))
    if not np.all(scale > 0):
        return np.full(len(degree), np.nan), degree
    Xs = X / scale
    gram = np.einsum("ij,ik->jk", Xs, Xs)
    if np.linalg.cond(gram) > 1e12:
        return np.full(len(degree), np.nan), degree
    gram_inv = np.linalg.inv(gram)
    coef = gram_inv @ np.einsum("ij,i->j", Xs, value) / scale
    xtx_inv_diag = np.diag(gram_inv) / scale**2
    with np.errstate(invalid="ignore", divide="ignore"):
        z = coef[:-1] / np.sqrt(n * xtx_inv_diag[:-1])
    if not np.all(np.isfinite(z)):
        z = np.full(len(degree), np.nan)
    return z, degree


def shrink_correlation(
    samples: NDArray[np.float64], min_eigenvalue: float = MIN_EIGENVALUE, extra: float = 0.0
) -> tuple[NDArray[np.float64], float]:
    """Correlation matrix of column variables from paired samples, shrunk towards the identity.

    Parameters
    ----------
    samples : ndarray, shape (q, p)
        ``q`` zero-mean samples of ``p`` variables; NaN marks a missing value
        (each pair uses the samples both have).
    min_eigenvalue : float
        Floor of the smallest eigenvalue of the result (dimensionless).
    extra : float
        Further shrinkage in [0, 1]: ``1 - lam = (1 - lam_SS) (1 - extra)``.

    Returns
    -------
    corr : ndarray, shape (p, p)
        ``(1 - lam) R + lam I``; unit diagonal.
    lam : float
        The shrinkage intensity used: the Schaefer-Strimmer estimate
        ``lam_SS = sum Var(r_ij) / sum r_ij**2`` over i != j, clipped to
        [0, 1], combined with ``extra``, and raised until the smallest
        eigenvalue is >= ``min_eigenvalue``.
    """
    s = np.asarray(samples, dtype=float)
    p = s.shape[1]
    if p == 0:
        return np.zeros((0, 0)), 0.0
    have = np.isfinite(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.sum(np.where(have, s * s, 0.0), axis=0) / have.sum(0))
        x = s / rms  # standardised (zero mean by construction)
    corr = np.eye(p)
    var_r = np.zeros((p, p))
    for i in range(p):
        for j in range(i + 1, p):
            both = have[:, i] & have[:, j]
            q = int(np.count_nonzero(both))
            if q < 2 or not (np.isfinite(rms[i]) and np.isfinite(rms[j])):
                continue
            w = x[both, i] * x[both, j]
            # correlation on the paired samples, and the sampling variance of it
            norm = math.sqrt(float(np.sum(x[both, i] ** 2) * np.sum(x[both, j] ** 2)))
            corr[i, j] = corr[j, i] = float(np.sum(w)) / norm if norm > 0 else 0.0
            var_r[i, j] = var_r[j, i] = float(np.var(w, ddof=1)) / q
    off = ~np.eye(p, dtype=bool)
    denom = float(np.sum(corr[off] ** 2))
    lam = float(np.clip(np.sum(var_r[off]) / denom, 0.0, 1.0)) if denom > 0 else 1.0
    lam = 1.0 - (1.0 - lam) * (1.0 - float(extra))
    ident = np.eye(p)
    while True:
        rs = (1.0 - lam) * corr + lam * ident
        if lam >= 1.0 or float(np.linalg.eigvalsh(rs).min()) >= min_eigenvalue:
            return rs, lam
        lam = min(1.0, lam + 0.02)


@dataclass
class ShellCovariance:
    """Covariance of the shell means; arrays over the ``n`` shells.

    Attributes
    ----------
    cov : ndarray, shape (n, n)
        Covariance [lj length**2]; NaN rows and columns for unusable shells.
    var_independent : ndarray, shape (n,)
        Independent-particle variance ``s**2 / N`` [lj length**2].
    var_spectral : ndarray, shape (n,)
        Low-l spectrum variance before any correction [lj length**2].
    r_mean : ndarray, shape (n,)
        Mean radius of the particles used in each shell [lj length].
    method : ndarray of int, shape (n,)
        ``METHOD_*`` flag of each shell's variance.
    l_max_used : ndarray of int, shape (n,)
        Highest degree fitted in each shell (-1 if none).
    n_modes : ndarray of int, shape (n,)
        Number of coefficients that estimate the shell's variance.
    shrinkage : float
        Shrinkage intensity of the correlation matrix (dimensionless).
    l_min, l_max : int
        Degrees used.
    reason : str
        Every fallback taken, or "".
    """

    cov: NDArray[np.float64]
    var_independent: NDArray[np.float64]
    var_spectral: NDArray[np.float64]
    r_mean: NDArray[np.float64]
    method: NDArray[np.int64]
    l_max_used: NDArray[np.int64]
    n_modes: NDArray[np.int64]
    shrinkage: float
    l_min: int
    l_max: int
    reason: str = ""
    coefficients: list = field(default_factory=list, repr=False)

    @property
    def sem(self) -> NDArray[np.float64]:
        """Standard error of each shell mean, sqrt(diag(cov)) [lj length]."""
        return np.sqrt(np.diag(self.cov))


def shell_covariance(
    rel: NDArray[np.float64],
    d_r: NDArray[np.float64],
    edges: NDArray[np.float64],
    *,
    l_min: int = DEFAULT_L_MIN,
    l_max: int = DEFAULT_L_MAX,
    min_particles_per_mode: float = MIN_PARTICLES_PER_MODE,
    min_eigenvalue: float = MIN_EIGENVALUE,
    keep: NDArray[np.bool_] | None = None,
    r_out: float | None = None,
    base: str = DEFAULT_BASE,
    correction: tuple[float, ...] | None = DEFAULT_CORRECTION,
    correlation_shrinkage: float | None = None,
) -> ShellCovariance:
    """Estimate the covariance of the shell means of ``d_r`` from one run.

    Parameters
    ----------
    rel : ndarray, shape (n, 3)
        Particle positions relative to the centre (before inflation) [lj length].
    d_r : ndarray, shape (n,)
        Radial displacements [lj length].
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length] (as :func:`kappamap.profile.shell_average`).
    l_min, l_max : int
        Harmonic degrees whose power estimates the variance (``1 <= l_min <= l_max``).
    min_particles_per_mode : float
        A shell fits degree ``L`` only with at least this many particles per
        fitted coefficient, ``(L + 1)**2 + 1``.
    min_eigenvalue : float
        Floor of the smallest eigenvalue of the shrunk correlation matrix.
    keep : ndarray of bool, shape (n,), optional
        Particles to use (e.g. without the wall layer); default all.
    r_out : float, optional
        Wall radius [lj length]; needed by ``correction`` (its argument is
        ``x = r_mean / r_out``).
    base : {"spectral", "independent"}
        The per-shell variance before the correction: the low-l spectrum
        estimate or the independent-particle variance.
    correction : tuple of float or None
        Coefficients ``c`` of the variance factor
        ``g(x) = exp(sum_i c_i x**i)``; None for no correction.
    correlation_shrinkage : float or None
        Extra shrinkage of the correlations (see :func:`shrink_correlation`);
        default ``CORRELATION_SHRINKAGE`` when ``correction`` is given, else 0
        (the uncorrected estimator).

    Returns
    -------
    ShellCovariance
    """
    rel = np.asarray(rel, dtype=float)
    d_r = np.asarray(d_r, dtype=float)
    edges = np.asarray(edges, dtype=float)
    n_shells = len(edges) - 1
    if not 1 <= l_min <= l_max:
        raise ValueError(f"need 1 <= l_min <= l_max, got l_min = {l_min}, l_max = {l_max}")
    r = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    ok = np.isfinite(r) & np.isfinite(d_r) & (r > 0)
    if keep is not None:
        ok &= np.asarray(keep, dtype=bool)
    idx = np.searchsorted(edges, r, side="right") - 1
    ok &= (idx >= 0) & (idx < n_shells)
    var_ind = np.full(n_shells, np.nan)
    var = np.full(n_shells, np.nan)
    method = np.full(n_shells, METHOD_UNUSABLE, dtype=np.int64)
    lmax_used = np.full(n_shells, -1, dtype=np.int64)
    n_modes = np.zeros(n_shells, dtype=np.int64)
    n_coef = _mode_count(l_max)
    z_all = np.full((n_coef, n_shells), np.nan)
    reasons: list[str] = []
    for k in range(n_shells):
        sel = ok & (idx == k)
        nk = int(np.count_nonzero(sel))
        if nk < 2:
            continue
        v = d_r[sel]
        var_ind[k] = float(np.var(v, ddof=1) / nk)
        method[k] = METHOD_FALLBACK_INDEPENDENT
        big_l = l_max
        while big_l >= l_min and (_mode_count(big_l) + 1) * min_particles_per_mode > nk:
            big_l -= 1
        if big_l < l_min:
            continue
        u = rel[sel] / r[sel, None]
        rr = r[sel]
        z, degree = shell_coefficients(u, rr - rr.mean(), v, big_l)
        if not np.all(np.isfinite(z)):
            continue
        use = degree >= l_min
        var[k] = float(np.mean(z[use] ** 2))
        method[k] = METHOD_SPECTRAL
        lmax_used[k] = big_l
        n_modes[k] = int(np.count_nonzero(use))
        z_all[: len(z), k] = np.where(use, z, np.nan)
    var_spectral = var.copy()
    if base == "independent":
        var = np.where(method == METHOD_SPECTRAL, var_ind, np.nan)
    elif base != "spectral":
        raise ValueError(f"base must be 'spectral' or 'independent', got {base!r}")
    spectral = method == METHOD_SPECTRAL
    fallback = method == METHOD_FALLBACK_INDEPENDENT
    if np.any(fallback):
        where = ", ".join(f"{edges[k]:g}-{edges[k + 1]:g}" for k in np.nonzero(fallback)[0])
        if base == "independent":
            var[fallback] = var_ind[fallback]
            method[fallback] = METHOD_FALLBACK_SCALED
            reasons.append(f"shells {where} lj length: too few particles for degree {l_min}; "
                           f"independent-particle variance (times the correction), no correlation "
                           f"with the other shells")
        elif np.any(spectral) and np.any(var_ind[spectral] > 0):
            ratio = float(np.median(var[spectral] / var_ind[spectral]))
            var[fallback] = ratio * var_ind[fallback]
            method[fallback] = METHOD_FALLBACK_SCALED
            reasons.append(f"shells {where} lj length: too few particles for degree {l_min}; "
                           f"independent-particle variance times {ratio:.3g} (median ratio of the "
                           f"estimated shells)")
        else:
            var[fallback] = var_ind[fallback]
            reasons.append(f"shells {where} lj length: too few particles for degree {l_min} in "
                           f"every shell; independent-particle variance")
    r_mean = np.full(n_shells, np.nan)
    np.divide(np.bincount(idx[ok], weights=r[ok], minlength=n_shells),
              np.bincount(idx[ok], minlength=n_shells), out=r_mean,
              where=np.bincount(idx[ok], minlength=n_shells) > 0)
    if correction is not None:
        if r_out is None or not r_out > 0:
            raise ValueError("a variance correction needs r_out > 0")
        var = var * variance_factor(r_mean / r_out, correction)
    usable = np.isfinite(var) & (var > 0)
    if np.any(np.isfinite(var) & ~(var > 0)):
        reasons.append("shells with zero variance left out (all displacements equal)")
    cov = np.full((n_shells, n_shells), np.nan)
    lam = math.nan
    ui = np.nonzero(usable)[0]
    if len(ui):
        if correlation_shrinkage is None:
            correlation_shrinkage = CORRELATION_SHRINKAGE if correction is not None else 0.0
        corr, lam = shrink_correlation(z_all[:, ui], min_eigenvalue, extra=correlation_shrinkage)
        sd = np.sqrt(var[ui])
        cov[np.ix_(ui, ui)] = corr * np.outer(sd, sd)
    return ShellCovariance(
        cov=cov, var_independent=var_ind, var_spectral=var_spectral, r_mean=r_mean, method=method, l_max_used=lmax_used, n_modes=n_modes,
        shrinkage=lam, l_min=int(l_min), l_max=int(l_max), reason="; ".join(reasons),
        coefficients=[z_all],
    )


def seed_covariance(
    d_r: NDArray[np.float64], min_eigenvalue: float = MIN_EIGENVALUE
) -> tuple[NDArray[np.float64], float, str]:
    """Covariance of the seed-mean profile from the scatter of the seeds.

    Parameters
    ----------
    d_r : ndarray, shape (n_seeds, n_shells)
        Shell means of every seed [lj length]; NaN where a seed lacks a shell.
    min_eigenvalue : float
        Floor of the smallest eigenvalue of the shrunk correlation matrix.

    Returns
    -------
    cov : ndarray, shape (n_shells, n_shells)
        Covariance of the mean over seeds [lj length**2]: the sample
        covariance divided by the number of seeds, its correlation shrunk
        towards the identity (Schaefer-Strimmer); NaN rows and columns for
        shells with fewer than 2 seeds.
    lam : float
        Shrinkage intensity.
    reason : str
        Why shells are NaN, or "".
    """
    y = np.asarray(d_r, dtype=float)
    n_seed, n_shell = y.shape
    have = np.isfinite(y)
    count = have.sum(0)
    cov = np.full((n_shell, n_shell), np.nan)
    ok = count >= 2
    reason = ""
    if not np.all(ok):
        reason = f"{int(np.count_nonzero(~ok))} shells with fewer than 2 seeds"
    ui = np.nonzero(ok)[0]
    if len(ui) == 0:
        return cov, math.nan, reason or "no shell with 2 seeds"
    dev = y[:, ui] - np.nanmean(y[:, ui], axis=0)
    var = np.nansum(dev * dev, axis=0) / (count[ui] - 1) / count[ui]
    corr, lam = shrink_correlation(dev, min_eigenvalue)
    sd = np.sqrt(var)
    cov[np.ix_(ui, ui)] = corr * np.outer(sd, sd)
    return cov, lam, reason
