"""Fit the classical and the screened model to shell-averaged profiles.

Subpackage layout (one job per module):

* :mod:`.selection` -- which shells are usable;
* :mod:`.covariance` -- whitening by the shell covariance (generalised least
  squares) and its explicit regularisation;
* :mod:`.search` -- the profile chi2 in the signed kappa2, the global search
  and the profile-likelihood interval;
* :mod:`.classify` -- the decision rule and the classes;
* :mod:`.core` -- :func:`fit_profile` (one run), :func:`fit_joint` (all seeds
  of a point, one shared kappa2) and :func:`fit_dataset` (a profile netCDF);
* :mod:`.result` -- :class:`FitResult`.

The user documentation is ``docs/fit.md``.
"""

from kappamap.fit.classify import (
    DELTA_BIC_ANOMALOUS,
    DELTA_BIC_QUASI_ELASTIC,
    MIN_SIGNAL_SNR,
    P_ACCEPT_CLASSICAL,
    RESPONSES,
    DecisionRule,
)
from kappamap.fit.core import ProfileInput, fit_dataset, fit_joint, fit_profile, profile_input
from kappamap.fit.covariance import COV_EIGEN_FLOOR
from kappamap.fit.result import FitResult
from kappamap.fit.search import DEFAULT_GRID_STEP, DEFAULT_KAPPA_MAX_FACTOR
from kappamap.fit.selection import DEFAULT_MIN_COUNT, MIN_SHELLS

__all__ = [
    "FitResult",
    "ProfileInput",
    "DecisionRule",
    "fit_profile",
    "fit_joint",
    "fit_dataset",
    "profile_input",
    "DELTA_BIC_ANOMALOUS",
    "DELTA_BIC_QUASI_ELASTIC",
    "P_ACCEPT_CLASSICAL",
    "MIN_SIGNAL_SNR",
    "MIN_SHELLS",
    "DEFAULT_MIN_COUNT",
    "DEFAULT_GRID_STEP",
    "DEFAULT_KAPPA_MAX_FACTOR",
    "COV_EIGEN_FLOOR",
    "RESPONSES",
]
