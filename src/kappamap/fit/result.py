"""The record of one fit: :class:`FitResult`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from kappamap.fit.selection import DEFAULT_MIN_COUNT

__all__ = ["FitResult"]

_NAN = math.nan


@dataclass
class FitResult:
    """Result of :func:`kappamap.fit.fit_profile` or :func:`kappamap.fit.fit_joint`.

    Lengths in lj length.  ``kappa2`` [lj length**-2] is signed (< 0: modified
    Bessel branch, "decays faster than classical"); ``kappa = sqrt|kappa2|``
    [lj length**-1]; ``kappa_lo, kappa_hi`` [lj length**-1] bound the
    profile-likelihood interval (``kappa_lo = 0`` when the ``kappa2`` interval
    contains 0, so the interval is asymmetric near kappa = 0); amplitudes are
    dimensionless; ``d0`` values [lj length] are the model at the physical
    ``r_in``; chi2, BIC, p-values, ``snr``, ``error_scale``,
    ``likelihood_ratio`` are dimensionless.

    ``covariance`` says which errors were used: ``"full"`` (generalised least
    squares with the shell covariance) or ``"diagonal"`` (``d_r_sem`` only);
    ``cov_regularisation`` says what was done to the covariance to make it
    invertible (empty: nothing); ``error_model`` is the profile's
    ``error_model`` attribute when the fit read a profile dataset.  ``n_seeds`` is 1 for a single run
    (``n_seeds_used`` of them had enough usable shells);
    ``amplitude_model`` is ``"per-seed"`` or ``"shared"`` for a joint fit.
    ``reason`` says why a result is undetermined (empty otherwise); ``notes``
    states any fallback taken (seeds left out, diagonal errors for a profile
    without a covariance).

    ``radii`` is the fit mode of the radii: ``"physical"`` (``r_out`` the
    wall radius, ``d0`` at the physical ``r_in``) or ``"floating"``
    (:mod:`kappamap.fit.floating`): then ``r_out_fit`` (screened) and
    ``r_out_fit_classical`` are the fitted wall radii [lj length] in
    ``[r_out_fit_min, r_out_fit_max]``, ``r_out_fit_lo, r_out_fit_hi`` their
    Delta chi2 = error_scale**2 range at grid resolution, ``r_in_fit`` and
    ``r_in_fit_classical`` the radii [lj length] where each fitted field
    reaches the imposed displacement ``d_imposed`` [lj length] of the
    inflated sphere's surface, and ``d0`` is still the model at the physical
    ``r_in``.
    """

    response: str = "undetermined"
    reason: str = ""
    notes: str = ""
    kappa2: float = _NAN
    kappa2_err: float = _NAN
    kappa2_lo: float = _NAN
    kappa2_hi: float = _NAN
    kappa: float = _NAN
    kappa_err: float = _NAN
    kappa_lo: float = _NAN
    kappa_hi: float = _NAN
    kappa_interval_at_bound: bool = False
    kappa_at_bound: bool = False
    branch: str = ""
    amplitude: float = _NAN
    amplitude_classical: float = _NAN
    amplitudes: list[float] = field(default_factory=list)
    amplitudes_classical: list[float] = field(default_factory=list)
    d0: float = _NAN
    d0_err: float = _NAN
    d0_classical: float = _NAN
    d0_classical_err: float = _NAN
    chi2_zero: float = _NAN
    chi2_classical: float = _NAN
    chi2_screened: float = _NAN
    dof_classical: int = 0
    dof_screened: int = 0
    n_params_classical: int = 1
    n_params_screened: int = 2
    chi2_red_classical: float = _NAN
    chi2_red_screened: float = _NAN
    p_classical: float = _NAN
    p_classical_stated: float = _NAN
    p_screened: float = _NAN
    error_scale: float = _NAN
    snr: float = _NAN
    likelihood_ratio: float = _NAN
    bic_classical: float = _NAN
    bic_screened: float = _NAN
    delta_bic: float = _NAN
    n_shells: int = 0
    n_seeds: int = 1
    n_seeds_used: int = 0
    amplitude_model: str = "per-seed"
    covariance: str = "diagonal"
    cov_regularisation: str = ""
    error_model: str = ""
    r_min_fit: float = _NAN
    r_max_fit: float = _NAN
    r_in: float = _NAN
    r_out: float = _NAN
    kappa2_search_min: float = _NAN
    kappa2_search_max: float = _NAN
    min_count: int = DEFAULT_MIN_COUNT
    inflate_errors: bool = True
    #: whether a free homogeneous dilation c r per seed was profiled out of both models
    dilation_nuisance: bool = False
    #: between-seed variance of a homogeneous dilation strain added to every seed's covariance
    #: [dimensionless]; NaN when not estimated (one seed, too few seeds, or switched off)
    dilation_tau2: float = _NAN
    #: how kappa_lo / kappa_hi were made: "profile likelihood", or "jackknife over seeds" (joint
    #: anomalous / fast-decay calls of 3 or more seeds, from their leave-one-seed-out refits)
    kappa_interval_method: str = "profile likelihood"
    #: jackknife standard error of the signed kappa from the leave-one-seed-out refits [1/lj length]
    kappa_jackknife_err: float = _NAN
    #: between-seed variance of each matched shell mean added to every seed's covariance
    #: [lj length^2, per unit amplitude^2 when the residuals were normalised] and the shells'
    #: radii [lj length] (kappamap.fit.shellscatter); empty when not estimated (under 3 seeds)
    shell_tau2: list[float] = field(default_factory=list)
    shell_scale_r: list[float] = field(default_factory=list)
    #: largest (stated + added) / stated variance of any seed's shell [dimensionless]; NaN when not estimated
    shell_scale_max: float = _NAN
    #: Cochran's Q of the seeds' dilation strains (expectation n_seeds - 1 without extra scatter)
    dilation_q: float = _NAN
    #: joint fits of 2 or more seeds with per-seed amplitudes (physical radii): likelihood-ratio statistic of one kappa2
    #: for all seeds against one per seed (in units of the joint errors), its degrees of freedom
    #: (seeds - 1) and chi2 p-value (kappamap.fit.heterogeneity); NaN / 0 otherwise
    kappa_heterogeneity_q: float = _NAN
    kappa_heterogeneity_dof: int = 0
    kappa_heterogeneity_p: float = _NAN
    #: joint "anomalous"/"fast-decay" calls: the refit without each seed (seed index, class, delta_bic, kappa)
    leave_one_seed_out: list[dict[str, Any]] = field(default_factory=list)
    #: the joint-fit check that turned a call of screening or fast decay into "undetermined":
    #: "seeds-disagree" or "leave-one-seed-out" (kappamap.fit.core.REFUSED_BY); empty when none did
    #: (``reason`` then says what was refused and why)
    refused_by: str = ""
    decision_rule: dict[str, float] = field(default_factory=dict)
    # floating-radii mode (kappamap.fit.floating); NaN in the physical mode
    radii: str = "physical"
    r_out_fit: float = _NAN
    r_out_fit_lo: float = _NAN
    r_out_fit_hi: float = _NAN
    r_out_fit_classical: float = _NAN
    r_out_fit_min: float = _NAN
    r_out_fit_max: float = _NAN
    r_out_fit_at_bound: bool = False
    r_in_fit: float = _NAN
    r_in_fit_classical: float = _NAN
    d_imposed: float = _NAN
    r_used: list[float] = field(default_factory=list, repr=False)

    def set_kappa_interval(self, s_lo: float, s_hi: float, at_bound: bool) -> None:
        """Fill the kappa2 and kappa intervals from the ends of the signed-kappa interval.

        ``s_lo``, ``s_hi`` are signed kappa (``sign(kappa2) sqrt|kappa2|``, 1/lj length);
        an interval that contains 0 gives ``kappa_lo = 0``.
        """
        self.kappa_interval_at_bound = at_bound
        self.kappa2_lo, self.kappa2_hi = s_lo * abs(s_lo), s_hi * abs(s_hi)
        self.kappa2_err = max(self.kappa2_hi - self.kappa2, self.kappa2 - self.kappa2_lo)
        if s_lo <= 0 <= s_hi:
            self.kappa_lo, self.kappa_hi = 0.0, max(abs(s_lo), abs(s_hi))
        else:
            self.kappa_lo, self.kappa_hi = min(abs(s_lo), abs(s_hi)), max(abs(s_lo), abs(s_hi))
        self.kappa_err = max(self.kappa_hi - self.kappa, self.kappa - self.kappa_lo)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict (floats, ints, bools, str, list, dict); NaN kept as float NaN."""
        out: dict[str, Any] = {}
        for f in fields(self):  # shallow: asdict's deep copy costs more than the values
            k, v = f.name, getattr(self, f.name)
            if isinstance(v, (bool, np.bool_)):
                out[k] = bool(v)
            elif isinstance(v, (int, np.integer)):
                out[k] = int(v)
            elif isinstance(v, (float, np.floating)):
                out[k] = float(v)
            elif isinstance(v, list):
                out[k] = [dict(x) if isinstance(x, dict) else float(x) for x in v]
            elif isinstance(v, dict):
                out[k] = {str(a): float(b) for a, b in v.items()}
            else:
                out[k] = v
        return out
