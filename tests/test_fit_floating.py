"""The floating-radii fit mode (kappamap.fit.floating) and the unchanged physical mode."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from kappamap.fit import fit_dataset, fit_joint, fit_profile, profile_input
from kappamap.fit.floating import effective_r_in, imposed_displacement
from kappamap.models import classical_from_d0, screened_from_d0

DATA = Path(__file__).parent / "data" / "real_profiles"
R_SHELLS = np.arange(1.5, 23.5, 1.0)  # lj length
R_WALL = 24.3  # lj length
D_IMPOSED = 0.15  # lj length: 30 % of a 0.5 sphere


def truth(kappa: float, r_in: float, r_out: float) -> np.ndarray:
    """Closed-form profile with d(r_in) = D_IMPOSED and d(r_out) = 0 (the paper's Eqs.)."""
    if kappa == 0:
        return classical_from_d0(R_SHELLS, D_IMPOSED, r_in, r_out)
    return screened_from_d0(R_SHELLS, D_IMPOSED, kappa**2, r_in, r_out)


@pytest.mark.parametrize("kappa, r_in, r_out", [(0.0, 0.9, 25.0), (0.4, 0.9, 25.0), (0.25, 0.6, 23.2)])
def test_noise_free_profiles_give_back_kappa_r_in_and_r_out(kappa, r_in, r_out):
    y = truth(kappa, r_in, r_out)
    sem = np.full_like(y, 1e-4 * np.abs(y).max())
    fit = fit_profile(R_SHELLS, y, sem, None, R_WALL, 0.65, radii="floating", d_imposed=D_IMPOSED)
    assert fit.radii == "floating"
    assert fit.kappa == pytest.approx(kappa, abs=1e-5)
    assert fit.r_out_fit == pytest.approx(r_out, abs=1e-4)
    assert fit.r_in_fit == pytest.approx(r_in, abs=1e-4)
    assert fit.chi2_screened == pytest.approx(0.0, abs=1e-6)
    assert fit.response == ("quasi-elastic" if kappa == 0 else "anomalous")
    if kappa == 0:  # the classical fit has its own r_out and finds the truth too
        assert fit.r_out_fit_classical == pytest.approx(r_out, abs=1e-4)
        assert fit.r_in_fit_classical == pytest.approx(r_in, abs=1e-4)


def test_the_physical_classical_model_cannot_fit_a_profile_whose_zero_is_not_at_the_wall():
    """A classical truth with r_out = 25 against the wall's 24.3: only the floating classical model fits it.

    (The physical screened model nearly does, with a small kappa2 > 0: near kappa = 0 a
    small kappa2 and a shift of r_out change the profile alike.)
    """
    y = truth(0.0, 0.9, 25.0)
    sem = np.full_like(y, 1e-5 * np.abs(y).max())
    physical = fit_profile(R_SHELLS, y, sem, None, R_WALL, 0.65)
    floating = fit_profile(R_SHELLS, y, sem, None, R_WALL, 0.65, radii="floating", d_imposed=D_IMPOSED)
    assert physical.chi2_classical > 100
    assert floating.chi2_classical < 1e-6
    assert physical.kappa2 > 0


def test_parameter_counts_and_evidence_include_r_out():
    rng = np.random.default_rng(5)
    y = truth(0.3, 0.9, 24.8) + rng.normal(0, 0.002, R_SHELLS.size)
    sem = np.full_like(y, 0.002)
    phys = fit_profile(R_SHELLS, y, sem, None, R_WALL, 0.65)
    flo = fit_profile(R_SHELLS, y, sem, None, R_WALL, 0.65, radii="floating", d_imposed=D_IMPOSED)
    assert (flo.n_params_classical, flo.n_params_screened) == (phys.n_params_classical + 1,
                                                               phys.n_params_screened + 1)
    assert flo.dof_screened == phys.dof_screened - 1
    n_log = math.log(flo.n_shells)
    s2 = flo.error_scale**2
    assert flo.bic_screened == pytest.approx(flo.chi2_screened / s2 + flo.n_params_screened * n_log)
    assert flo.delta_bic == pytest.approx(flo.bic_classical - flo.bic_screened)
    # both models gain r_out: neither chi2 can be worse than with the wall radius inside the range
    assert flo.chi2_screened <= phys.chi2_screened + 1e-9
    assert flo.chi2_classical <= phys.chi2_classical + 1e-9
    assert flo.r_out_fit_min <= flo.r_out_fit_lo <= flo.r_out_fit <= flo.r_out_fit_hi <= flo.r_out_fit_max


def test_noisy_profiles_recover_r_in_and_cover_kappa():
    """30 noisy draws at kappa = 0.3: the interval covers in 0.45-0.95 of them (nominal 0.68) and
    r_in, r_out scatter about their truths."""
    rng = np.random.default_rng(11)
    y = truth(0.3, 0.9, 24.8)
    sem = np.full_like(y, 0.002)
    fits = [fit_profile(R_SHELLS, y + rng.normal(0, sem), sem, None, R_WALL, 0.65, radii="floating",
                        d_imposed=D_IMPOSED) for _ in range(30)]
    covered = np.mean([f.kappa_lo <= 0.3 <= f.kappa_hi for f in fits])
    assert 0.45 <= covered <= 0.95
    assert np.median([f.r_in_fit for f in fits]) == pytest.approx(0.9, abs=0.03)
    assert np.median([f.r_out_fit for f in fits]) == pytest.approx(24.8, abs=0.3)


def test_effective_r_in_matches_the_classical_closed_form():
    # A (R^3 / r^2 - r) = d  <=>  r^3 + (d / A) r^2 - R^3 = 0
    A, R, d = 2e-4, 24.0, 0.1
    roots = np.roots([1.0, d / A, 0.0, -R**3])
    expected = float(max(x.real for x in roots if abs(x.imag) < 1e-12 and x.real > 0))
    assert effective_r_in(A, 0.0, R, d) == pytest.approx(expected, rel=1e-9)
    assert math.isnan(effective_r_in(A, 0.0, R, 1e4))  # reached only at r = 0.017 < R_IN_FLOAT_MIN
    assert imposed_displacement(0.65, 0.5) == pytest.approx(0.15)


def test_unknown_radii_mode_is_refused():
    with pytest.raises(ValueError, match="radii"):
        fit_profile(R_SHELLS, truth(0.0, 0.9, 25.0), np.ones(R_SHELLS.size), None, R_WALL, 0.65,
                    radii="free")


def reference():
    return json.loads((DATA / "reference_fits.json").read_text())


KEYS = ("response", "kappa", "kappa_lo", "kappa_hi", "kappa2", "delta_bic", "chi2_classical",
        "chi2_screened", "d0", "d0_err", "d0_classical", "error_scale", "n_shells", "covariance")


def same(a, b):
    if isinstance(b, str) or isinstance(b, int) and not isinstance(b, bool):
        return a == b
    if b is None:
        return a is None or not math.isfinite(a)
    # the kappa search refines to 1e-6 (test_ensemble_fit checks it against brute force)
    return a == pytest.approx(b, rel=1e-6, abs=1e-12)


def test_physical_mode_reproduces_the_saved_fits_of_real_runs():
    """Three real N = 4000 runs, fitted by the version recorded in reference_fits.json."""
    ref = reference()
    for name, expected in ref["single"].items():
        got = fit_dataset(xr.load_dataset(DATA / name), radii="physical").to_dict()
        assert got["radii"] == "physical"
        bad = {k: (got[k], expected[k]) for k in KEYS if not same(got[k], expected[k])}
        assert not bad, f"{name}: {bad}"
    datasets = [xr.load_dataset(DATA / n) for n in ref["joint_files"]]
    profiles = [profile_input(ds)[0] for ds in datasets]
    r_out, r_in = float(datasets[0].attrs["r_out"]), float(datasets[0].attrs["r_in"])
    # the references predate the leave-one-seed-out check, which can only relabel an
    # anomalous or fast-decay call as undetermined, the between-seed dilation variance and the
    # per-shell scale from the seeds' scatter: compare the fit itself without them
    joint = fit_joint(profiles, r_out, r_in, leave_one_seed_out=False, dilation_scatter_variance=False,
                      shell_scatter_variance=False).to_dict()
    bad = {k: (joint[k], ref["joint"][k]) for k in KEYS if not same(joint[k], ref["joint"][k])}
    assert not bad
    checked = fit_joint(profiles, r_out, r_in, dilation_scatter_variance=False,
                        shell_scatter_variance=False).to_dict()
    assert checked["response"] in (joint["response"], "undetermined")
    assert checked["kappa"] == pytest.approx(joint["kappa"], rel=1e-12)


def test_floating_mode_on_real_runs_reads_the_imposed_displacement_from_the_profile():
    ds = xr.load_dataset(sorted(DATA.glob("*.nc"))[0])
    fit = fit_dataset(ds, radii="floating")
    assert fit.d_imposed == pytest.approx(ds.attrs["r_in"] - ds.attrs["r_in_before"])
    assert fit.r_out_fit_min == pytest.approx(0.9 * ds.attrs["r_out"])
    assert fit.r_out_fit_max == pytest.approx(1.1 * ds.attrs["r_out"])
    assert fit.r_out_fit_min <= fit.r_out_fit <= fit.r_out_fit_max
    assert fit.chi2_screened <= fit_dataset(ds).chi2_screened + 1e-9


def test_the_config_schema_refuses_an_unknown_radii_mode_by_name():
    import copy

    import yaml

    from conftest import REPO
    from kappamap.config import SCHEMA, validate_config
    from kappamap.files import InputError

    schema = yaml.safe_load(SCHEMA.read_text())
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    good = copy.deepcopy(config)
    good.setdefault("analysis", {})["radii"] = "floating"
    validate_config(good, schema)
    config.setdefault("analysis", {})["radii"] = "free"
    with pytest.raises(InputError, match="analysis.radii"):
        validate_config(config, schema)


def test_kappamap_fit_radii_floating_prints_the_fitted_radii(tmp_path):
    from kappamap.cli import main

    out = tmp_path / "fit.json"
    name = sorted(DATA.glob("*.nc"))[0]
    assert main(["fit", str(name), "--radii", "floating", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["radii"] == "floating" and record["n_params_screened"] == 3
    assert record["r_out_fit_min"] <= record["r_out_fit"] <= record["r_out_fit_max"]


@pytest.mark.workflow
def test_analysis_radii_floating_refits_a_finished_sweep_without_rerunning_lammps(tiny_sweep, tmp_path):
    """On a copy of the finished tiny sweep: only the analyses and the aggregates run again."""
    import shutil

    import yaml

    from conftest import snakemake

    workdir = tmp_path / "sweep"
    shutil.copytree(tiny_sweep, workdir, symlinks=True)
    config = yaml.safe_load((workdir / "tiny.yaml").read_text())
    config.setdefault("analysis", {})["radii"] = "floating"
    (workdir / "floating.yaml").write_text(yaml.safe_dump(config))
    dry = snakemake(workdir, "-n", "--configfile", "floating.yaml")
    stats = (dry.stdout + dry.stderr).split("Job stats:")[1]
    planned = {m.group(1) for m in re.finditer(r"^(\w+)\s+\d+$", stats, flags=re.M)}
    assert "analyse" in planned and not {"pack", "inflate"} & planned, planned
    snakemake(workdir, "--configfile", "floating.yaml")
    results = sorted((workdir / "results" / "runs").glob("protocol~*/**/result.json"))
    assert results
    for path in results:
        fit = json.loads(path.read_text())["fit"]
        assert fit["radii"] == "floating" and fit["options"]["radii"] == "floating"
        assert fit["n_params_screened"] == fit["n_params_classical"] + 1
    with xr.open_dataset(workdir / "results" / "phase_map_summary.nc") as summary:
        assert summary.attrs["fit_radii"] == "floating"
        assert "r_out_fit" in summary and "r_in_fit" in summary


def test_floating_mode_uses_its_own_calibrated_threshold_unless_one_is_given():
    from kappamap.fit import DecisionRule
    from kappamap.fit.floating import DELTA_BIC_ANOMALOUS_FLOATING

    y, sem = truth(0.3, 0.9, 24.8), np.full(R_SHELLS.size, 0.01)
    args = (R_SHELLS, y, sem, None, R_WALL, 0.65)
    assert fit_profile(*args, radii="floating").decision_rule["delta_bic_anomalous"] == DELTA_BIC_ANOMALOUS_FLOATING
    assert fit_profile(*args, radii="floating", delta_bic_anomalous=6).decision_rule["delta_bic_anomalous"] == 6
    assert fit_profile(*args, radii="floating", rule=DecisionRule()).decision_rule["delta_bic_anomalous"] == 8
    assert fit_profile(*args).decision_rule["delta_bic_anomalous"] == 8
