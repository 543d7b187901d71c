"""A candidate error model applied to a real profile (validation/coverage.py --variance-model)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from kappamap.shellnoise import DEFAULT_CORRECTION

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from coverage import load_variance_model, rescale_variance  # noqa: E402

PROFILE = sorted((REPO / "tests" / "data" / "real_profiles").rglob("*.nc"))[0]


def _model(terms, coefficients):
    return {"name": "test", "fit": "test", "terms": list(terms), "coefficients": list(coefficients)}


def _correlation(cov):
    sd = np.sqrt(np.diag(cov))
    return cov / np.outer(sd, sd)


def test_the_profile_s_own_correction_changes_nothing_and_a_factor_scales_every_shell():
    real = xr.load_dataset(PROFILE)
    same = rescale_variance(real, 4000, 1e-3, _model(["x"], DEFAULT_CORRECTION))
    np.testing.assert_allclose(same["d_r_cov"], real["d_r_cov"], rtol=1e-12)
    c0, c1 = DEFAULT_CORRECTION
    doubled = rescale_variance(real, 4000, 1e-3, _model(["x"], [c0 + math.log(2.0), c1]))
    np.testing.assert_allclose(doubled["d_r_cov"], 2 * real["d_r_cov"], rtol=1e-12)
    np.testing.assert_allclose(doubled["d_r_sem"], math.sqrt(2) * real["d_r_sem"], rtol=1e-12)
    # a factor growing with x reshapes the variances but keeps the correlations
    tilted = rescale_variance(real, 4000, 1e-3, _model(["x"], [c0, c1 + 1.0]))
    x = real["r_mean"].to_numpy() / real.attrs["r_out"]
    np.testing.assert_allclose(np.diag(tilted["d_r_cov"]), np.exp(x) * np.diag(real["d_r_cov"]), rtol=1e-12)
    np.testing.assert_allclose(_correlation(tilted["d_r_cov"].to_numpy()), _correlation(real["d_r_cov"].to_numpy()),
                               atol=1e-12)


def test_size_and_pressure_terms_act_through_n_and_p():
    real = xr.load_dataset(PROFILE)
    c0, c1 = DEFAULT_CORRECTION
    model = _model(["x", "log_n", "log_p"], [c0, c1, 0.5, -1.0])
    at_reference = rescale_variance(real, 4000, 1e-3, model)  # log(N / 4000) = log(P / k_n / 1e-3) = 0
    np.testing.assert_allclose(at_reference["d_r_cov"], real["d_r_cov"], rtol=1e-12)
    larger_softer = rescale_variance(real, 16000, 1e-4, model)  # 0.5 log 4 - log 0.1
    np.testing.assert_allclose(larger_softer["d_r_cov"], real["d_r_cov"] * 4 ** 0.5 * 10.0, rtol=1e-12)
    with pytest.raises(ValueError, match="P/k_n"):
        rescale_variance(real, 4000, math.nan, model)  # a run without its pressure is refused, not left as it was


def test_candidates_are_read_from_the_committed_size_analysis():
    path = REPO / "validation" / "results" / "seed_scatter_by_n.json"
    model = load_variance_model(path, "x_log_n_by_log_p")
    assert model["terms"] == ["x", "log_n", "log_p", "log_n_times_log_p"] and len(model["coefficients"]) == 5
    with pytest.raises(ValueError, match="cut_shell"):
        load_variance_model(path, "x_cut_shell")  # needs the shell's place, not only x, N and P/k_n
