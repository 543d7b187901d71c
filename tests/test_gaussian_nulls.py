"""The decision rule on Gaussian nulls drawn from real profiles' own covariances (a fast version of
validation/gaussian_nulls.py).

With noise exactly as the error model states it, the rule alone is tested: the kappa search over
the screened family, the BIC penalty and the error scaling.  Fails if the false-"anomalous" rate
on classical truth or the kappa-interval coverage on screened truth leaves a band wide enough for
the binomial scatter of the draws.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from kappamap.fit import fit_dataset

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from gaussian_nulls import null_profiles  # noqa: E402

PROFILES = sorted((REPO / "tests" / "data" / "real_profiles").glob("*.nc"))


def test_gaussian_nulls_of_real_profiles():
    assert len(PROFILES) == 3
    rng = np.random.default_rng(11)
    false, classical, covered, screened = 0, 0, 0, 0
    for path in PROFILES:
        nulls, n_shells = null_profiles(xr.load_dataset(path), (0.5,), 60, rng)
        assert n_shells >= 8
        for name, kappa, ds in nulls:
            fr = fit_dataset(ds)
            if name == "classical":
                classical += 1
                false += fr.response == "anomalous"
            elif math.isfinite(fr.kappa_lo) and math.isfinite(fr.kappa_hi):
                screened += 1
                covered += fr.kappa_lo <= kappa <= fr.kappa_hi
    # 180 classical nulls: a 2 % rate gives at most 9 with 99.9 % probability
    assert classical == 180 and false <= 9, f"{false} of {classical} Gaussian classical nulls called anomalous"
    # a 0.68 coverage gives 0.57-0.79 of 170+ intervals with 99.9 % probability; the error scaling
    # max(1, sqrt(chi2 / dof)) only widens intervals, so the band leaves more room above
    assert screened >= 170
    assert 0.57 <= covered / screened <= 0.85, f"coverage {covered}/{screened}"
