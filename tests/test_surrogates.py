"""Surrogates from a real tiny LAMMPS run: the decision rule's false-anomalous rate and coverage.

A fast version of validation/calibrate.py on the 400-sphere run of the
fixtures: a few classical and screened surrogates, profiled with the error
model and fitted with the GLS fit.  It fails if the false-"anomalous" rate or
the kappa-interval coverage drifts out of a band wide enough for the binomial
scatter of a few dozen surrogates.
"""

from __future__ import annotations

import math

import numpy as np

from kappamap.fit import fit_dataset
from kappamap.models import classical_basis
from kappamap.profile import profile_from_radial, radial_displacement
from kappamap.surrogates import (
    SECTOR_DIRECTIONS,
    classical_truth,
    clean_residual,
    screened_truth,
    sector_index,
    surrogate,
)

from kappamap.profile import DEFAULT_SHELL_WIDTH as SHELL_WIDTH  # noqa: E402
from kappamap.profile import DEFAULT_WALL_EXCLUSION as WALL_EXCLUSION  # noqa: E402

# the workflow's defaults; the tiny system (r_out ~ 5.2) then has 3 fitted shells


def test_sectors_have_equal_solid_angle():
    rng = np.random.default_rng(0)
    u = rng.standard_normal((60000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    frac = np.bincount(sector_index(u), minlength=len(SECTOR_DIRECTIONS)) / len(u)
    np.testing.assert_allclose(frac, 1 / 12, atol=0.005)


def test_surrogate_keeps_truth_and_flips_noise(tiny_run):
    record, pack_dir, out = tiny_run
    rd = radial_displacement(pack_dir / "state.dump", out / "state.dump")
    r_out = float(record["derived"]["r_out"])
    edges = SHELL_WIDTH * np.arange(math.ceil(r_out / SHELL_WIDTH) + 1)
    residual, amp = clean_residual(rd, r_out, edges, r_min=rd.r_in)
    # the classical fit was subtracted: residual orthogonal to the basis (least squares)
    b = classical_basis(rd.r, r_out)
    base = rd.d_r - amp * b
    assert abs(np.sum(base * b)) < 1e-8 * np.sum(np.abs(base * b))
    zero = surrogate(rd, residual, lambda r: np.zeros_like(r), edges, r_out, np.random.default_rng(1),
                     shell_mean_factor=None)
    np.testing.assert_allclose(np.abs(zero.d_r), np.abs(np.nan_to_num(residual)), rtol=1e-12)
    truth = classical_truth(amp, r_out)
    one = surrogate(rd, np.zeros(len(rd.r)), truth, edges, r_out, np.random.default_rng(2))
    np.testing.assert_allclose(one.d_r, truth(rd.r), rtol=1e-12)


def test_false_anomalous_rate_and_coverage_on_real_noise(tiny_run):
    record, pack_dir, out = tiny_run
    rd = radial_displacement(pack_dir / "state.dump", out / "state.dump")
    r_out = float(record["derived"]["r_out"])
    edges = SHELL_WIDTH * np.arange(math.ceil(r_out / SHELL_WIDTH) + 1)
    residual, amp = clean_residual(rd, r_out, edges, r_min=rd.r_in)
    rng = np.random.default_rng(3)
    d0 = amp * float(classical_basis(rd.r_in, r_out))
    n = 30
    anomalous, covered, fitted = 0, 0, 0
    truths = {"classical": classical_truth(amp, r_out), "screened": screened_truth(0.8, d0, rd.r_in, r_out)}
    for name, truth in truths.items():
        for _ in range(n):
            sur = surrogate(rd, residual, truth, edges, r_out, rng)
            ds = profile_from_radial(sur, r_out, shell_width=SHELL_WIDTH, slab_half_width=None,
                                     wall_exclusion=WALL_EXCLUSION)
            fr = fit_dataset(ds)
            if name == "classical":
                anomalous += fr.response == "anomalous"
            elif math.isfinite(fr.kappa_lo) and math.isfinite(fr.kappa_hi):
                fitted += 1
                covered += fr.kappa_lo <= 0.8 <= fr.kappa_hi
    # binomial bands for 30 draws: a 5 % false rate gives <= 5 of 30 with 99 % probability;
    # a 0.68 coverage gives 13-27 of 30 with 99.9 % probability
    assert anomalous <= 5, f"{anomalous} of {n} classical surrogates called anomalous"
    assert fitted >= 25
    assert 0.43 <= covered / fitted <= 0.9, f"coverage {covered}/{fitted}"


def test_cleaning_degree_removes_an_l3_pattern_and_keeps_the_shell_means(tiny_run):
    """``l_remove = 3`` removes an added degree-3 pattern that ``l_remove = 2`` keeps; l = 0 is never touched."""
    import dataclasses

    from kappamap.shellnoise import real_harmonics

    record, pack_dir, out = tiny_run
    rd = radial_displacement(pack_dir / "state.dump", out / "state.dump")
    r_out = float(record["derived"]["r_out"])
    edges = SHELL_WIDTH * np.arange(math.ceil(r_out / SHELL_WIDTH) + 1)
    unit = rd.rel_before / rd.r[:, None]
    scale = float(np.nanstd(rd.d_r))
    pattern = scale * real_harmonics(unit, 3)[:, 9 + 2]  # Y_3,-1: orthogonal to every l <= 2 pattern
    patterned = dataclasses.replace(rd, d_r=rd.d_r + pattern)
    base2, _ = clean_residual(rd, r_out, edges, l_remove=2, r_min=rd.r_in)
    base3, _ = clean_residual(rd, r_out, edges, l_remove=3, r_min=rd.r_in)
    with2, _ = clean_residual(patterned, r_out, edges, l_remove=2, r_min=rd.r_in)
    with3, _ = clean_residual(patterned, r_out, edges, l_remove=3, r_min=rd.r_in)
    shells = np.searchsorted(edges, rd.r, side="right") - 1
    # only shells with enough particles for the degree-3 fit (16 coefficients and a slope) are cleaned
    cleaned = np.isin(shells, [k for k in range(len(edges) - 1) if np.count_nonzero(shells == k) >= 3 * 17])
    assert cleaned.sum() > len(rd.r) // 2
    size = np.sqrt(np.mean(pattern[cleaned] ** 2))
    kept2 = np.sqrt(np.mean((with2 - base2)[cleaned] ** 2)) / size
    kept3 = np.sqrt(np.mean((with3 - base3)[cleaned] ** 2)) / size
    assert kept2 > 0.8, f"l_remove = 2 removed {1 - kept2:.0%} of a degree-3 pattern"
    assert kept3 < 0.1, f"l_remove = 3 kept {kept3:.0%} of a degree-3 pattern"
    # the l = 0 part (the run's shell-mean noise) is kept: removing the sampled l >= 1 patterns moves a
    # shell's mean by less than its independent-particle standard error
    for k in np.unique(shells[cleaned]):
        sel = shells == k
        sem = np.std(base2[sel], ddof=1) / math.sqrt(sel.sum())
        assert abs(np.mean(base3[sel]) - np.mean(base2[sel])) < sem
        assert abs(np.mean(with3[sel]) - np.mean(base3[sel])) < sem
