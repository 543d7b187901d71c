"""Fits of one profile (:func:`fit_profile`) and of all seeds of a point (:func:`fit_joint`).

Both go through the same steps: usable shells (:mod:`.selection`), whitening
by the shell covariance (:mod:`.covariance`), the kappa search and its
profile-likelihood interval (:mod:`.search`), the evidence, and the class
(:mod:`.classify`).  A single run is a joint fit of one seed.

Error inflation (inflate, never deflate)
----------------------------------------
If the screened (more general) fit has ``chi2 / dof > 1`` the errors are
scaled by ``error_scale = sqrt(chi2_screened / dof_screened)`` (PDG-style):
the interval threshold becomes ``Delta chi2 = error_scale**2``, the d0 errors
grow and the chi2 entering the BICs, the likelihood ratio, ``snr`` and the
classical acceptance p-value ``p_classical`` are divided by
``error_scale**2``, so every decision uses the same errors
(``p_classical_stated`` keeps the p-value with the stated errors).  A chi2
per dof below 1 is not used to shrink errors.  ``inflate_errors=False``
switches this off (for an error model that is known to be right).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
# the Student t quantile from scipy.special (what scipy.stats.t.ppf calls): importing scipy.stats
# cost 0.7 s of every 3 s analysis job
from scipy.special import chdtrc, stdtrit

from kappamap.fit.classify import DecisionRule, classify
from kappamap.fit.covariance import COV_EIGEN_FLOOR, make_whiteners
from kappamap.fit.dilation import MIN_SEEDS_DILATION, dilation_scatter, with_dilation_variance
from kappamap.fit.shellscatter import MIN_SEEDS_SHELL_SCATTER, shell_scatter, with_shell_variance
from kappamap.fit.floating import (
    DELTA_BIC_ANOMALOUS_FLOATING,
    R_OUT_FLOAT_RANGE,
    RADII_MODES,
    fit_floating,
    imposed_displacement,
)
from kappamap.fit.heterogeneity import P_SEEDS_DISAGREE, kappa_heterogeneity
from kappamap.fit.result import FitResult
from kappamap.fit.search import (
    DEFAULT_GRID_STEP,
    Block,
    Problem,
    Search,
    default_bounds,
    kappa_interval,
    search_kappa,
    signed_kappa2,
)
from kappamap.fit.selection import DEFAULT_MIN_COUNT, MIN_SHELLS, select_shells
from kappamap.models import screened_basis

if TYPE_CHECKING:  # xarray is only needed by the caller of fit_dataset
    import xarray as xr

__all__ = ["ProfileInput", "fit_profile", "fit_joint", "fit_dataset", "profile_input", "REFUSED_BY"]

_NAN = math.nan
#: two-sided probability of one standard deviation of a normal law
ONE_SIGMA = 0.6826894921370859
#: fewest leave-one-seed-out refits from which the jackknife interval is made
MIN_SEEDS_JACKKNIFE = 3
#: names of the joint-fit checks that can refuse a call (``FitResult.refused_by``)
REFUSED_SEEDS_DISAGREE = "seeds-disagree"
REFUSED_LEAVE_ONE_OUT = "leave-one-seed-out"
REFUSED_BY = (REFUSED_SEEDS_DISAGREE, REFUSED_LEAVE_ONE_OUT)
_RULE_FIELDS = {f.name for f in fields(DecisionRule)}


@dataclass
class ProfileInput:
    """One seed's shell profile (arrays of shape (n,), ``cov`` (n, n)); lengths in lj length.

    ``r`` radii; ``d_r`` shell means; ``d_r_sem`` standard errors; ``count``
    particles per shell (None: no cut); ``cov`` covariance [lj length**2]
    (None: independent shells with ``d_r_sem``); ``r_spread`` radial spread
    of the particles per shell (None: point evaluation).
    """

    r: ArrayLike
    d_r: ArrayLike
    d_r_sem: ArrayLike
    count: ArrayLike | None = None
    cov: ArrayLike | None = None
    r_spread: ArrayLike | None = None


def _rule_of(rule: DecisionRule | None, overrides: Mapping[str, Any]) -> DecisionRule:
    unknown = set(overrides) - _RULE_FIELDS
    if unknown:
        raise TypeError(f"unknown fit options {sorted(unknown)}; decision-rule options are "
                        f"{sorted(_RULE_FIELDS)}")
    base = rule or DecisionRule()
    return DecisionRule(**{**base.as_dict(), **{k: float(v) for k, v in overrides.items()}})


def fit_profile(
    r: ArrayLike,
    d_r: ArrayLike,
    d_r_sem: ArrayLike,
    count: ArrayLike | None,
    r_out: float,
    r_in: float,
    *,
    cov: ArrayLike | None = None,
    r_spread: ArrayLike | None = None,
    **options: Any,
) -> FitResult:
    """Fit the classical and the screened model to one profile and classify the response.

    Parameters
    ----------
    r : array_like, shape (n,)
        Shell radii (centres or mean particle radii) [lj length].
    d_r : array_like, shape (n,)
        Shell-mean radial displacement [lj length].
    d_r_sem : array_like, shape (n,)
        Its standard error [lj length]; shells with NaN or non-positive values are dropped.
    count : array_like, shape (n,), or None
        Particles per shell; shells with ``count < min_count`` are dropped (None: no cut).
    r_out : float
        Wall radius [lj length], where both models vanish.
    r_in : float
        Physical radius of the inflated sphere [lj length]; ``d0`` is the model
        there.  NaN gives NaN ``d0``.
    cov : array_like, shape (n, n), optional
        Covariance of the shell means [lj length**2]: generalised least
        squares on the usable shells (NaN rows/columns: unusable shells).
        Absent: independent shells with ``d_r_sem`` (diagonal).
    r_spread : array_like, shape (n,), optional
        Standard deviation of the particle radii in each shell [lj length];
        the model value of a shell is then ``(m(r - s) + m(r + s)) / 2``
        (removes the curvature bias of a point evaluation).  Use with ``r`` =
        mean particle radius per shell.
    **options
        Of :func:`fit_joint`: ``min_count``, ``r_min``, ``r_max``,
        ``kappa2_bounds``, ``grid_step``, ``inflate_errors``,
        ``cov_eigen_floor``, ``rule`` and the :class:`DecisionRule` fields.

    Returns
    -------
    FitResult
        Never raises for degenerate data: ``response = "undetermined"`` and
        ``reason`` then say what was wrong.
    """
    profile = ProfileInput(r=r, d_r=d_r, d_r_sem=d_r_sem, count=count, cov=cov, r_spread=r_spread)
    return fit_joint([profile], r_out, r_in, **options)


def _seed_labels(labels: Sequence[Any] | None, n: int) -> list[str]:
    """How reasons and notes name the ``n`` seeds: ``labels`` as text, or their positions 0 to n - 1."""
    if labels is None:
        return [str(i) for i in range(n)]
    if len(labels) != n:
        raise ValueError(f"seed_labels has {len(labels)} entries for {n} profiles")
    return [str(label) for label in labels]


def _blocks(profiles: Sequence[ProfileInput], r_out: float, r_min: float, r_max: float,
            min_count: int, eigen_floor: float, dilation_nuisance: bool = False,
            labels: Sequence[str] | None = None
            ) -> tuple[list[Block], list[int], list[str], list[str], list[str]]:
    """Usable, whitened blocks, their seed indices; the covariance kinds, regularisation notes, drop reasons.

    Notes and reasons name a seed by ``labels[i]``, as :func:`_seed_labels` made them
    (default: its position ``i``)."""
    if labels is None:
        labels = _seed_labels(None, len(profiles))
    selected, used, dropped = [], [], []
    for i, p in enumerate(profiles):
        shells, why = select_shells(p.r, p.d_r, p.d_r_sem, p.count, r_out, r_min, r_max,
                                    min_count=min_count, cov=p.cov, r_spread=p.r_spread)
        if why:
            dropped.append(f"seed {labels[i]}: {why}" if len(profiles) > 1 else why)
            continue
        selected.append(shells)
        used.append(i)
    whiteners = make_whiteners([s.sem for s in selected], [s.cov for s in selected], eigen_floor)
    blocks, kinds, notes = [], [], []
    for i, shells, (whiten, kind, note) in zip(used, selected, whiteners):
        # a homogeneous dilation c r has the shell mean c r_mean exactly (r = the mean particle radius)
        nuisance = whiten(shells.r)[:, None] if dilation_nuisance else None
        blocks.append(Block(x=shells.r, spread=shells.spread, y=whiten(shells.d_r), whiten=whiten,
                            nuisance=nuisance))
        kinds.append(kind)
        if note:
            notes.append(f"seed {labels[i]}: {note}" if len(profiles) > 1 else note)
    return blocks, used, kinds, notes, dropped


def fit_joint(
    profiles: Sequence[ProfileInput],
    r_out: float,
    r_in: float,
    *,
    shared_amplitude: bool = False,
    min_count: int = DEFAULT_MIN_COUNT,
    r_min: float | None = None,
    r_max: float | None = None,
    kappa2_bounds: tuple[float, float] | None = None,
    grid_step: float = DEFAULT_GRID_STEP,
    inflate_errors: bool = True,
    cov_eigen_floor: float = COV_EIGEN_FLOOR,
    dilation_nuisance: bool = False,
    dilation_scatter_variance: bool = True,
    shell_scatter_variance: bool = True,
    leave_one_seed_out: bool = True,
    seeds_agree_check: bool = True,
    p_seeds_disagree: float = P_SEEDS_DISAGREE,
    seed_labels: Sequence[Any] | None = None,
    rule: DecisionRule | None = None,
    radii: str = "physical",
    d_imposed: float | None = None,
    r_out_range: tuple[float, float] = R_OUT_FLOAT_RANGE,
    evidence_only: bool = False,
    **rule_fields: float,
) -> FitResult:
    """Fit all seeds of one parameter point at once: one kappa2, each seed its own errors.

    Parameters
    ----------
    profiles : sequence of ProfileInput
        One profile per seed (shell grids may differ).  Seeds without
        :data:`~kappamap.fit.selection.MIN_SHELLS` usable shells are left out
        and named in ``notes``.
    r_out, r_in : float
        Wall radius and physical radius of the inflated sphere [lj length].
    shared_amplitude : bool
        One amplitude for all seeds (True) or one per seed (False, default;
        see ``docs/fit.md`` for the measurement behind the default).
    min_count, r_min, r_max
        Shell selection (see :mod:`kappamap.fit.selection`); r in lj length,
        ``r_min`` defaults to ``r_in`` (0 if NaN), ``r_max`` to ``r_out``.
    kappa2_bounds : (float, float), optional
        Search range of the signed kappa2 [lj length**-2] (default from the shell spacing).
    grid_step : float
        Grid step in signed kappa times r_out [dimensionless].
    inflate_errors : bool
        Scale errors by ``sqrt(chi2_red_screened)`` when it exceeds 1.
    cov_eigen_floor : float
        Covariance regularisation (see :mod:`kappamap.fit.covariance`).
    dilation_nuisance : bool
        Add a free homogeneous dilation ``c r`` per seed to both models and
        profile it out (a free displacement of the excluded wall layer; see
        docs/fit.md).  Both models get one parameter more per seed, so the
        evidence's parameter difference is unchanged.
    dilation_scatter_variance : bool
        With at least :data:`~kappamap.fit.dilation.MIN_SEEDS_DILATION` fitted
        seeds (and no ``dilation_nuisance``), add to every seed's covariance
        the between-seed variance ``tau2`` of a homogeneous dilation ``c r``,
        estimated from the seeds' own scatter (default True; see
        :mod:`kappamap.fit.dilation`; ``dilation_tau2`` and
        ``dilation_q`` record it).  A common signal is not counted as scatter.
    shell_scatter_variance : bool
        With at least :data:`~kappamap.fit.shellscatter.MIN_SEEDS_SHELL_SCATTER`
        fitted seeds, add to every seed's covariance the between-seed variance
        of each shell mean beyond the stated errors (Paule-Mandel, estimated
        from the seeds; default True; see :mod:`kappamap.fit.shellscatter`;
        ``shell_tau2`` and ``shell_scale_max`` record it).  It only ever adds
        variance, and a common signal is not counted as scatter.
    leave_one_seed_out : bool
        With two or more fitted seeds, an "anomalous" (or "fast-decay") joint
        call must survive leaving out each seed in turn, else it becomes
        "undetermined" with a reason naming the seed (default True; the
        refits are listed in ``FitResult.leave_one_seed_out``).
    seeds_agree_check : bool
        With two or more fitted seeds, per-seed amplitudes and physical radii, an "anomalous"
        (or "fast-decay") joint call becomes "undetermined" when the seeds
        disagree on kappa: the likelihood-ratio test of one kappa2 for all
        against one per seed (:mod:`kappamap.fit.heterogeneity`) has a p-value
        below ``p_seeds_disagree`` (default True; ``kappa_heterogeneity_q``,
        ``_dof`` and ``_p`` are recorded for every such fit).
    p_seeds_disagree : float
        Level of that test [dimensionless] (default
        :data:`~kappamap.fit.heterogeneity.P_SEEDS_DISAGREE`, calibrated on
        real-noise nulls, docs/error-model.md).
    seed_labels : sequence, optional
        How ``reason`` and ``notes`` name each profile's seed (for example its
        seed number; default: its 0-based position in ``profiles``).  The
        refits of ``FitResult.leave_one_seed_out`` are listed by position.
    rule : DecisionRule, optional
        Classification thresholds; single fields may also be passed as keywords.
    radii : {"physical", "floating"}
        ``"physical"`` (default): the model vanishes at the wall radius
        ``r_out``.  ``"floating"``: the model's ``r_out`` is fitted too, in
        ``r_out_range`` times ``r_out``, in both models (one parameter more
        each), and ``r_in_fit`` is where the fitted field reaches
        ``d_imposed`` (see :mod:`kappamap.fit.floating`); its default
        "anomalous" threshold is ``DELTA_BIC_ANOMALOUS_FLOATING`` = 12
        (calibrated) unless ``rule`` or ``delta_bic_anomalous`` is given.
    d_imposed : float, optional
        Imposed displacement of the inflated sphere's surface [lj length]
        (floating mode only; None: ``r_in_fit`` is NaN).
    r_out_range : (float, float)
        Range of the fitted ``r_out`` in units of ``r_out`` (floating mode only).
    evidence_only : bool
        Only what the class needs (physical radii): the search, both fits, the
        evidence and the class, with the same values as a full fit; no kappa
        interval, no d0 and its errors, no test that the seeds agree (their
        fields stay NaN).  The leave-one-seed-out refits use it: they ask only
        whether the call survives.

    Returns
    -------
    FitResult
        Never raises for degenerate data.

    Raises
    ------
    TypeError
        For an unknown option; ValueError for ``kappa2_bounds`` with lo > hi,
        arrays of unequal lengths, ``seed_labels`` of another length than
        ``profiles`` or an unknown ``radii``.
    """
    if radii not in RADII_MODES:
        raise ValueError(f"radii must be one of {RADII_MODES}, got {radii!r}")
    if radii == "floating" and rule is None and "delta_bic_anomalous" not in rule_fields:
        rule_fields = {**rule_fields, "delta_bic_anomalous": DELTA_BIC_ANOMALOUS_FLOATING}
    decision = _rule_of(rule, rule_fields)
    res = FitResult(r_in=float(r_in), r_out=float(r_out), min_count=int(min_count),
                    inflate_errors=bool(inflate_errors), n_seeds=len(profiles),
                    dilation_nuisance=bool(dilation_nuisance),
                    amplitude_model="shared" if shared_amplitude else "per-seed",
                    decision_rule=decision.as_dict())
    if kappa2_bounds is not None and not float(kappa2_bounds[0]) <= float(kappa2_bounds[1]):
        raise ValueError(f"kappa2_bounds must be (lo, hi) with lo <= hi, got {kappa2_bounds}")
    if not (math.isfinite(r_out) and r_out > 0):
        res.reason = f"r_out = {r_out} is not a positive finite radius"
        return res
    if not profiles:
        res.reason = "no profiles to fit"
        return res
    r_lo = r_min if r_min is not None else (float(r_in) if math.isfinite(r_in) else 0.0)
    r_hi = r_max if r_max is not None else float(r_out)
    labels = _seed_labels(seed_labels, len(profiles))
    blocks, used, kinds, notes, dropped = _blocks(profiles, float(r_out), r_lo, r_hi, min_count,
                                                  cov_eigen_floor, dilation_nuisance, labels)
    res.covariance = ("full" if kinds and all(k == "full" for k in kinds)
                      else "mixed" if "full" in kinds else "diagonal")
    res.cov_regularisation = "; ".join(notes)
    res.notes = "; ".join(dropped)
    res.n_shells = int(sum(len(b.x) for b in blocks))
    res.n_seeds_used = len(blocks)
    if not blocks:
        res.reason = "; ".join(dropped) if len(profiles) == 1 else (
            f"no seed has >= {MIN_SHELLS} usable shells: " + "; ".join(dropped))
        return res
    if shell_scatter_variance and len(blocks) >= MIN_SEEDS_SHELL_SCATTER:
        shells = shell_scatter(blocks, float(r_out))
        res.shell_scale_r, res.shell_tau2 = list(shells.r), list(shells.tau2)
        res.shell_scale_max = shells.max_scale
        if shells.note:
            res.notes = "; ".join(filter(None, [res.notes, shells.note]))
        blocks = with_shell_variance(blocks, shells.added)
    if dilation_scatter_variance and not dilation_nuisance and len(blocks) >= MIN_SEEDS_DILATION:
        scatter = dilation_scatter(blocks, float(r_out))
        res.dilation_tau2, res.dilation_q = scatter.tau2, scatter.q
        blocks = with_dilation_variance(blocks, scatter.tau2)
    problem = Problem(blocks=blocks, r_out=float(r_out), shared_amplitude=bool(shared_amplitude))
    res.r_used = [float(v) for b in blocks for v in b.x]
    res.r_min_fit = float(min(b.x[0] for b in blocks))
    res.r_max_fit = float(max(b.x[-1] for b in blocks))
    bounds = default_bounds([b.x for b in blocks]) if kappa2_bounds is None else (
        float(kappa2_bounds[0]), float(kappa2_bounds[1]))
    res.kappa2_search_min, res.kappa2_search_max = bounds
    if radii == "floating":
        problem_s, problem_c, scale2 = fit_floating(res, blocks, used, bounds, grid_step,
                                                    bool(shared_amplitude), d_imposed, r_out_range)
        _fill_d0(res, problem_s, scale2, problem_classical=problem_c)
        _fill_evidence(res, problem_s, scale2)
        classify(res, decision)
        return res
    search = search_kappa(problem, bounds, grid_step)
    scale2 = _fill_fit(res, problem, search, inflate_errors, used)
    if evidence_only:  # the class depends on the search and the evidence alone
        _fill_evidence(res, problem, scale2)
        classify(res, decision)
        return res
    s_lo, s_hi, at_bound = kappa_interval(problem, search, scale2)
    res.set_kappa_interval(float(s_lo), float(s_hi), at_bound)
    _fill_d0(res, problem, scale2)
    _fill_evidence(res, problem, scale2)
    classify(res, decision)
    het = kappa_heterogeneity(problem, search, scale2)
    if het is not None:
        res.kappa_heterogeneity_q, res.kappa_heterogeneity_dof, res.kappa_heterogeneity_p = het.q, het.dof, het.p
        if seeds_agree_check and res.response in ("anomalous", "fast-decay") and het.p < p_seeds_disagree:
            res.reason = (f"{res.response} only as a mixture: the {het.dof + 1} seeds disagree on kappa "
                          f"(one kappa for all against one per seed: Q = {het.q:.3g} on {het.dof} dof, "
                          f"p = {het.p:.2g} < {p_seeds_disagree:g})")
            res.response, res.refused_by = "undetermined", REFUSED_SEEDS_DISAGREE
    if leave_one_seed_out and res.response in ("anomalous", "fast-decay") and len(blocks) > 1:
        _check_each_seed(res, profiles, used, labels, r_out, r_in, dict(
            shared_amplitude=shared_amplitude, min_count=min_count, r_min=r_min, r_max=r_max,
            kappa2_bounds=kappa2_bounds, grid_step=grid_step, inflate_errors=inflate_errors,
            cov_eigen_floor=cov_eigen_floor, dilation_nuisance=dilation_nuisance,
            dilation_scatter_variance=dilation_scatter_variance, shell_scatter_variance=shell_scatter_variance,
            seeds_agree_check=False, rule=decision))
    return res


def _check_each_seed(res: FitResult, profiles: Sequence[ProfileInput], used: list[int], labels: list[str],
                     r_out: float, r_in: float, options: dict[str, Any]) -> None:
    """A joint call of screening (or fast decay) must not hinge on one seed.

    The joint fit is repeated without each fitted seed in turn; if any of those
    fits has another class, the point becomes "undetermined" and ``reason``
    names the seed and what the others say.  The refits ask only whether the
    evidence survives, so they skip the test that the seeds agree on kappa
    (which the full set has passed).  One packing whose deviation from
    the others lies along the model, far beyond its stated errors, can
    otherwise carry the evidence of the whole point (measured on the seed
    scatter of real runs; docs/fit.md).  The refits compute only the evidence
    and the class (``evidence_only``): an anomalous point of n seeds costs
    n + 1 searches.
    """
    res.leave_one_seed_out = []
    signed = []
    for i in used:
        rest = [p for j, p in enumerate(profiles) if j != i]
        sub = fit_joint(rest, r_out, r_in, leave_one_seed_out=False, evidence_only=True, **options)
        res.leave_one_seed_out.append({"seed": i, "response": sub.response, "delta_bic": sub.delta_bic,
                                       "kappa": sub.kappa})
        signed.append(math.copysign(sub.kappa, sub.kappa2))
        if sub.response != res.response and res.reason == "":
            res.reason = (f"{res.response} only with seed {labels[i]}: without it the other {len(used) - 1} seeds "
                          f"give {sub.response} (delta_bic = {sub.delta_bic:.3g}, kappa = {sub.kappa:.3g})")
    _jackknife_interval(res, np.asarray(signed))
    if res.reason:
        res.response, res.refused_by = "undetermined", REFUSED_LEAVE_ONE_OUT


def _jackknife_interval(res: FitResult, signed: NDArray[np.float64]) -> None:
    """Replace the kappa interval by the seeds' own scatter: the jackknife over the leave-one-out refits.

    The profile-likelihood interval is only as good as each seed's stated
    covariance; the jackknife standard error ``sqrt((n - 1) / n * sum (s_i -
    s_mean)**2)`` of the signed kappa ``s`` measures the seed-to-seed scatter
    itself.  The interval becomes ``s_hat -+ t sd`` with Student's ``t`` for
    ``n - 1`` degrees of freedom at the 68.27 % level.  Needs 3 or more seeds.
    Measured on the seed scatter of real runs (docs/error-model.md), the
    profile-likelihood interval of a joint fit covers 0.40-0.78 of injected
    truths, the jackknife 0.53-0.67.
    """
    n = len(signed)
    if n < MIN_SEEDS_JACKKNIFE or not np.all(np.isfinite(signed)):
        return
    sd = math.sqrt((n - 1) / n * float(np.sum((signed - signed.mean()) ** 2)))
    res.kappa_jackknife_err = sd
    s_hat = math.copysign(res.kappa, res.kappa2)
    half = float(stdtrit(n - 1, 0.5 + ONE_SIGMA / 2)) * sd
    res.set_kappa_interval(s_hat - half, s_hat + half, res.kappa_interval_at_bound)
    res.kappa_interval_method = "jackknife over seeds"


def _per_seed(values: NDArray[np.float64], used: list[int], n_seeds: int) -> list[float]:
    out = [_NAN] * n_seeds
    for i, v in zip(used, values):
        out[i] = float(v)
    return out


def _fill_fit(res: FitResult, problem: Problem, search: Search, inflate: bool, used: list[int]) -> float:
    """Both fits' parameters and goodness; returns the error scale squared.

    ``amplitudes`` and ``amplitudes_classical`` have one entry per input seed,
    NaN for seeds left out; ``amplitude`` and ``amplitude_classical`` are
    their means over the fitted seeds.
    """
    n, k = problem.n_data, problem.n_amplitudes + problem.n_nuisance
    res.n_params_classical, res.n_params_screened = k, k + 1
    res.dof_classical, res.dof_screened = n - k, n - k - 1
    res.chi2_zero = problem.chi2_zero()
    k2 = float(signed_kappa2(search.s_best))
    chi2_both, amps_both = problem.fit(np.array([0.0, k2]))  # classical and screened in one call
    amps_c, amps = amps_both[:1], amps_both[1:]
    res.chi2_classical = float(chi2_both[0])
    res.amplitudes_classical = _per_seed(amps_c[0], used, res.n_seeds)
    res.amplitude_classical = float(np.mean(amps_c[0]))
    res.kappa2, res.kappa = k2, abs(search.s_best)
    res.amplitudes = _per_seed(amps[0], used, res.n_seeds)
    res.amplitude = float(np.mean(amps[0]))
    res.branch = ("oscillatory (j1, y1)" if k2 > 0 else "modified (i1, k1)" if k2 < 0
                  else "classical (kappa2 = 0)")
    res.chi2_screened = search.chi2_best
    res.kappa_at_bound = search.at_bound
    res.chi2_red_classical = res.chi2_classical / res.dof_classical if res.dof_classical > 0 else _NAN
    res.chi2_red_screened = res.chi2_screened / res.dof_screened if res.dof_screened > 0 else _NAN
    res.p_screened = float(chdtrc(res.dof_screened, res.chi2_screened)) if res.dof_screened > 0 else _NAN
    res.p_classical_stated = (float(chdtrc(res.dof_classical, res.chi2_classical))
                              if res.dof_classical > 0 else _NAN)
    red = res.chi2_red_screened
    scale2 = max(1.0, red) if inflate and math.isfinite(red) else 1.0
    res.error_scale = math.sqrt(scale2)
    res.p_classical = (float(chdtrc(res.dof_classical, res.chi2_classical / scale2))
                       if res.dof_classical > 0 else _NAN)
    return scale2


def _fill_d0(res: FitResult, problem: Problem, scale2: float,
             problem_classical: Problem | None = None) -> None:
    """d0 of the mean amplitude, both models, with linearised errors.

    ``problem_classical`` is the classical fit's problem when its ``r_out``
    differs (floating radii); default ``problem``.
    """
    r_in, R = res.r_in, problem.r_out
    if not (math.isfinite(r_in) and r_in > 0):
        return
    pc = problem if problem_classical is None else problem_classical
    bc_in = float(screened_basis(r_in, 0.0, pc.r_out))
    res.d0_classical = res.amplitude_classical * bc_in
    scale_c = max(1.0, res.chi2_red_classical) if res.inflate_errors and math.isfinite(
        res.chi2_red_classical) else 1.0
    res.d0_classical_err = _d0_error(pc, 0.0, _fitted(res.amplitudes_classical), r_in,
                                     scale_c, vary_kappa=False)
    res.d0 = res.amplitude * float(screened_basis(r_in, res.kappa2, R))
    res.d0_err = _d0_error(problem, res.kappa2, _fitted(res.amplitudes), r_in, scale2,
                           vary_kappa=True)


def _fitted(values: list[float]) -> NDArray[np.float64]:
    v = np.asarray(values, dtype=float)
    return v[np.isfinite(v)]


def _d0_error(problem: Problem, k2: float, amps: NDArray[np.float64], r_in: float, scale2: float,
              vary_kappa: bool) -> float:
    """Linearised error of ``mean(amplitudes) * b(r_in; k2)`` from the Fisher matrix.

    Parameters are the amplitudes (one, or one per block) and, if
    ``vary_kappa``, kappa2; the Jacobian is taken in whitened units.  Its
    columns never mix blocks (an amplitude column is its block's basis, zero
    elsewhere), so the Fisher matrix ``J^T J`` is assembled from per-block dot
    products instead of the padded Jacobian.
    """
    R = problem.r_out
    h = 1e-6 * max(1.0, abs(k2)) if k2 != 0 else 1e-8
    nb, shared = len(problem.blocks), problem.shared_amplitude
    n_amp = 1 if shared else nb
    k2s = np.array([k2, k2 + h, k2 - h]) if vary_kappa else np.array([k2])
    at = problem.whitened_padded(k2s)  # (blocks, rows b, b(k2 + h), b(k2 - h), shells), zero padding
    b0 = at[:, 0, :]
    bb = np.einsum("bn,bn->b", b0, b0)
    n_par = n_amp + int(vary_kappa)
    fisher = np.zeros((n_par, n_par))
    if shared:
        fisher[0, 0] = bb.sum()
    else:
        fisher[np.arange(nb), np.arange(nb)] = bb
    b_all = screened_basis(np.full(len(k2s), r_in), k2s, R)  # b(r_in) at the same kappa2 values
    b_in = float(b_all[0])
    g = [b_in / n_amp] * n_amp
    if vary_kappa:
        dcol = np.asarray(amps, dtype=float)[:, None] * (at[:, 1, :] - at[:, 2, :]) / (2 * h)
        cross = np.einsum("bn,bn->b", b0, dcol)
        if shared:
            fisher[0, -1] = fisher[-1, 0] = cross.sum()
        else:
            fisher[:nb, -1] = fisher[-1, :nb] = cross
        fisher[-1, -1] = float(np.einsum("bn,bn->", dcol, dcol))
        g.append(float(np.mean(amps)) * float((b_all[1] - b_all[2]) / (2 * h)))
    try:
        cov = np.linalg.inv(fisher) * scale2
    except np.linalg.LinAlgError:
        return _NAN
    gv = np.asarray(g)
    v = float(gv @ cov @ gv)
    return math.sqrt(v) if v >= 0 and math.isfinite(v) else _NAN


def _fill_evidence(res: FitResult, problem: Problem, scale2: float) -> None:
    n_log = math.log(problem.n_data)
    res.bic_classical = res.chi2_classical / scale2 + res.n_params_classical * n_log
    res.bic_screened = res.chi2_screened / scale2 + res.n_params_screened * n_log
    res.delta_bic = res.bic_classical - res.bic_screened
    res.likelihood_ratio = (res.chi2_classical - res.chi2_screened) / scale2
    res.snr = math.sqrt(max(res.chi2_zero - res.chi2_screened, 0.0) / scale2)


def profile_input(ds: xr.Dataset | Mapping[str, Any], *, radius: str = "r_mean",
                  use_cov: bool = True) -> tuple[ProfileInput, str]:
    """A :class:`ProfileInput` from a profile dataset or a result record's ``profile`` block.

    Parameters
    ----------
    ds : xarray.Dataset or mapping
        With ``r``, ``d_r``, ``d_r_sem`` and optionally ``count``, ``r_mean``,
        ``r_std``, ``d_r_cov`` (shape (n, n) [lj length**2]).
    radius : str
        ``"r_mean"`` (mean particle radius per shell, with ``r_std`` as the
        spread; the shell centre where it is NaN) or ``"r"`` (shell centres).
    use_cov : bool
        Use ``d_r_cov`` when present.

    Returns
    -------
    (ProfileInput, str)
        The input and a note (non-empty when a profile has no covariance and
        the diagonal ``d_r_sem`` is used).
    """
    def arr(name: str) -> NDArray[np.float64] | None:
        if name not in ds:
            return None
        v = ds[name]
        return np.asarray(v.to_numpy() if hasattr(v, "to_numpy") else v, dtype=float)

    rc = arr("r")
    assert rc is not None, "profile has no 'r'"
    if radius not in ("r", "r_mean"):
        raise ValueError(f"radius must be 'r_mean' or 'r', got {radius!r}")
    rm, rs = arr("r_mean"), arr("r_std")
    rr, spread = rc, None
    if radius == "r_mean" and rm is not None:
        rr = np.where(np.isfinite(rm), rm, rc)
        if rs is not None:
            spread = np.where(np.isfinite(rm), rs, 0.0)
    cov = arr("d_r_cov") if use_cov else None
    note = "" if cov is not None or not use_cov else (
        "no d_r_cov in the profile: independent-shell errors d_r_sem used (diagonal)")
    return ProfileInput(r=rr, d_r=arr("d_r"), d_r_sem=arr("d_r_sem"), count=arr("count"),
                        cov=cov, r_spread=spread), note


def fit_dataset(ds: xr.Dataset, *, radius: str = "r_mean", use_cov: bool = True,
                **options: Any) -> FitResult:
    """Fit a profile dataset from :func:`kappamap.profile.profile_dataset`.

    Parameters
    ----------
    ds : xarray.Dataset
        With variables ``d_r``, ``d_r_sem``, ``count`` on coordinate ``r``,
        optionally ``r_mean``, ``r_std`` and ``d_r_cov`` (dims ``("r", "r_")``,
        lj length**2), and attributes ``r_out``, ``r_in``.
    radius : str
        ``"r_mean"`` (default; see :func:`profile_input`) or ``"r"``.
    use_cov : bool
        Generalised least squares with ``d_r_cov`` when the dataset has it
        (default).  Without it the diagonal ``d_r_sem`` is used and
        ``FitResult.notes`` says so.
    **options
        Passed to :func:`fit_joint` (``r_spread`` overrides the dataset's ``r_std``).
        With ``radii="floating"`` and no ``d_imposed``, ``d_imposed`` is
        ``r_in - r_in_before`` of the dataset's attributes.

    Returns
    -------
    FitResult
    """
    profile, note = profile_input(ds, radius=radius, use_cov=use_cov)
    if options.get("radii") == "floating" and options.get("d_imposed") is None:
        options["d_imposed"] = imposed_displacement(float(ds.attrs.get("r_in", math.nan)),
                                                    float(ds.attrs.get("r_in_before", math.nan)))
    if "r_spread" in options:
        profile.r_spread = options.pop("r_spread")
    res = fit_joint([profile], float(ds.attrs["r_out"]), float(ds.attrs.get("r_in", math.nan)),
                    **options)
    res.notes = "; ".join(filter(None, [note, res.notes]))
    res.error_model = str(ds.attrs.get("error_model", ""))
    return res
