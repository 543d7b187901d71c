"""Classes of a fitted response and the decision rule that assigns them.

``delta_bic = bic_classical - bic_screened`` with
``bic = chi2 / error_scale**2 + n_params ln(n_data)``; the screened model has
one parameter (kappa2) more than the classical one, whatever the number of
amplitudes.  In order:

1. too few usable shells, or no significant signal (``snr = sqrt((chi2_zero -
   chi2_screened) / error_scale**2) < min_signal_snr``): ``"undetermined"``;
2. ``delta_bic > delta_bic_anomalous``: strong evidence for the Bessel
   equation with ``kappa2 != 0``.  Then, unless the best kappa is at the search
   bound (``"undetermined"``):

   * ``kappa2 > 0``: ``"anomalous"`` (dipole screening, oscillatory j1/y1
     branch; the theory's ``kappa2 = mu1**2 / (mu2 (lambda + 2 mu)) >= 0``);
   * ``kappa2 < 0``: ``"fast-decay"`` (modified i1/k1 branch: the profile
     decays faster than the classical ``1/r**2``; NOT dipole screening and not
     counted as anomalous);

3. ``delta_bic < delta_bic_quasi_elastic`` and the classical fit acceptable
   (chi2 p-value, with the same error scale as the evidence, ``>=
   p_accept_classical``): ``"quasi-elastic"``;
4. otherwise ``"undetermined"`` (positive but not strong evidence, or neither
   model describes the data).

The thresholds are module constants (below) and fields of
:class:`DecisionRule`; a fit takes ``rule=DecisionRule(...)`` or any of its
fields as keyword options, so calibrated values can be set without code
changes.  Their false-positive rates on real-noise nulls are measured by the
calibration (``validation/``), not here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from kappamap.fit.result import FitResult

__all__ = [
    "DecisionRule", "classify", "RESPONSES",
    "DELTA_BIC_ANOMALOUS", "DELTA_BIC_QUASI_ELASTIC", "P_ACCEPT_CLASSICAL", "MIN_SIGNAL_SNR",
]

#: delta_bic above which kappa2 != 0 is strongly preferred.  Calibrated on real-noise nulls
#: (validation/calibrate.py, docs/error-model.md): on 1152 classical surrogates of the 96 real
#: N = 4000 runs, 8 gives 1.6 +- 0.4 % false "anomalous" (6, Kass & Raftery's "strong": 2.6 +- 0.5 %).
DELTA_BIC_ANOMALOUS = 8.0
#: delta_bic below which screening is "not worth more than a bare mention" (Kass & Raftery 1995).
DELTA_BIC_QUASI_ELASTIC = 2.0
#: smallest chi2 p-value of an acceptable classical fit (same error scale as the evidence).
P_ACCEPT_CLASSICAL = 1e-3
#: smallest signal-to-noise ratio (in sigma) of the best model against d_r = 0.
MIN_SIGNAL_SNR = 3.0

#: the classes, in the order of their integer codes in the phase map.
RESPONSES = ("quasi-elastic", "anomalous", "undetermined", "fast-decay")


@dataclass(frozen=True)
class DecisionRule:
    """Thresholds of the classification (all dimensionless); defaults are the module constants."""

    delta_bic_anomalous: float = DELTA_BIC_ANOMALOUS
    delta_bic_quasi_elastic: float = DELTA_BIC_QUASI_ELASTIC
    p_accept_classical: float = P_ACCEPT_CLASSICAL
    min_signal_snr: float = MIN_SIGNAL_SNR

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def classify(res: FitResult, rule: DecisionRule) -> None:
    """Set ``res.response`` and ``res.reason`` from its evidence (in place)."""
    res.decision_rule = rule.as_dict()
    if not res.snr >= rule.min_signal_snr:
        res.response = "undetermined"
        res.reason = (f"no significant displacement signal: snr = {res.snr:.3g} sigma "
                      f"< {rule.min_signal_snr:g}")
    elif res.delta_bic > rule.delta_bic_anomalous:
        if res.kappa_at_bound:
            res.response = "undetermined"
            res.reason = (f"delta_bic = {res.delta_bic:.3g} favours kappa2 != 0 but the best "
                          f"kappa2 = {res.kappa2:.4g} is at the search bound")
        elif res.kappa2 > 0:
            res.response, res.reason = "anomalous", ""
        else:
            res.response, res.reason = "fast-decay", ""
    elif res.delta_bic < rule.delta_bic_quasi_elastic:
        if res.p_classical >= rule.p_accept_classical:
            res.response, res.reason = "quasi-elastic", ""
        else:
            res.response = "undetermined"
            res.reason = (f"classical fit poor (chi2/dof = {res.chi2_red_classical:.3g}, "
                          f"p = {res.p_classical:.2g} < {rule.p_accept_classical:g}) and screening "
                          f"not better (delta_bic = {res.delta_bic:.3g}); errors may be "
                          f"underestimated")
    else:
        res.response = "undetermined"
        res.reason = (f"{rule.delta_bic_quasi_elastic:g} <= delta_bic = {res.delta_bic:.3g} <= "
                      f"{rule.delta_bic_anomalous:g}: evidence for kappa2 != 0 positive but not strong")
