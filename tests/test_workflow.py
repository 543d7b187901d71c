"""The real Snakemake DAG on the tiny config: a full sweep, reruns, edits, kills and failures."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from conftest import REPO, TINY, installed_lammps_version, make_copy, snakemake
from kappamap.sweep import protocol_id

pytestmark = pytest.mark.workflow


def planned_jobs(workdir: Path, *args: str) -> dict[str, int]:
    """Jobs a dry run would execute, per rule."""
    proc = snakemake(workdir, "-n", *args)
    text = proc.stdout + proc.stderr
    if "Nothing to be done" in text:
        return {}
    stats = text.split("Job stats:")[1]
    jobs = {}
    for line in stats.splitlines()[3:]:
        m = re.match(r"^(\w+)\s+(\d+)$", line.strip())
        if not m:
            break
        jobs[m.group(1)] = int(m.group(2))
    jobs.pop("total", None)
    jobs.pop("all", None)
    return jobs


def write_config(path: Path, **overrides) -> Path:
    config = yaml.safe_load(TINY.read_text())
    for section, values in overrides.items():
        if isinstance(values, dict):
            config.setdefault(section, {}).update(values)
        else:
            config[section] = values
    path.write_text(yaml.safe_dump(config))
    return path


def simulation_defaults() -> dict:
    """The simulation section as the workflow sees it: config/config.yaml merged with tiny.yaml."""
    merged = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["simulation"]
    merged.update(yaml.safe_load(TINY.read_text()).get("simulation", {}))
    return merged


def checksums(paths) -> dict[str, str]:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths}


def test_lint_and_snakefmt_pass():
    lint = subprocess.run([sys.executable, "-m", "snakemake", "--lint"], cwd=REPO, capture_output=True,
                          text=True)
    assert lint.returncode == 0, lint.stdout + lint.stderr
    assert "good condition" in lint.stdout + lint.stderr
    fmt = subprocess.run([str(Path(sys.executable).parent / "snakefmt"), "--check", "."], cwd=REPO,
                         capture_output=True, text=True)
    assert fmt.returncode == 0, fmt.stdout + fmt.stderr


@pytest.mark.parametrize("section, override, key", [
    ("sweep", {"phi": [0.8]}, "phi"),
    ("sweep", {"phi": [0.0]}, "phi"),
    ("sweep", {"k_n": [-2000.0]}, "k_n"),
    ("sweep", {"inflation": [0.0]}, "inflation"),
    ("sweep", {"inflation": [100.0]}, "inflation"),
    ("simulation", {"force_tolerance": 0.0}, "force_tolerance"),
    ("simulation", {"ke_tolerance": -1.0e-9}, "ke_tolerance"),
    ("simulation", {"gamma_nn": 500.0}, "gamma_nn"),
    ("sweep", {"k_n": ["2e5"]}, "k_n"),
    ("simulation", {"max_steps_pack": 1.5}, "max_steps_pack"),
    ("size_scaling", {"curves": "fixed-N"}, "curves"),
])
def test_bad_config_stops_before_any_job(tmp_path, section, override, key):
    workdir = make_copy(tmp_path / "wf")
    bad = write_config(tmp_path / "bad.yaml", **{section: override})
    proc = snakemake(workdir, "-n", "--configfile", str(bad), check=False)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "Error validating config file" in text
    assert key in text
    assert not (workdir / "results").exists()


def test_tiny_sweep_phase_map(tiny_sweep):
    with xr.open_dataset(tiny_sweep / "results" / "phase_map.nc") as ds:
        assert dict(ds.sizes) == {"n_atoms": 1, "k_n": 2, "phi": 1, "drag_ratio": 1, "inflation": 2, "seed": 2}
        for name in ("kappa", "kappa_err", "kappa2", "delta_bic", "response", "d0", "pressure",
                     "contact_number", "contacts_changed", "contact_damping_ratio", "converged",
                     "final_max_force", "healthy", "d2min_mean", "nonaffine_fraction"):
            assert name in ds, name
            assert ds[name].attrs.get("units") and ds[name].attrs.get("long_name"), name
        for name in ds.coords:
            assert ds[name].attrs.get("units"), name
        assert ds.response.attrs["flag_meanings"] == "quasi-elastic anomalous undetermined fast-decay"
        assert ds.attrs["lammps_version"] == installed_lammps_version()
        assert json.loads(ds.attrs["config"])["sweep"]["n_atoms"] == [500]
        assert np.isfinite(ds.pressure.values).all() and (ds.pressure.values > 0).all()
        assert (ds.converged.values == 1).all()
        run_dirs = ds.run_dir.values.ravel()
        assert all((tiny_sweep / d / "result.json").exists() for d in run_dirs)
        # stiffness sets the pressure at fixed phi, and the seeds are on their own axis
        p = ds.pressure.mean(["seed", "inflation"]).squeeze()
        assert float(p.sel(k_n=2e5) / p.sel(k_n=2000.0)) == pytest.approx(100.0, rel=0.2)
        # a larger inflation moves the packings further from affine on average (not in every
        # packing: an avalanche can be triggered by either inflation)
        d2 = ds.d2min_mean.squeeze()
        assert float(d2.sel(inflation=30.0).mean()) > float(d2.sel(inflation=10.0).mean())
        assert ((ds.nonaffine_fraction >= 0) & (ds.nonaffine_fraction <= 1)).all()
    with xr.open_dataset(tiny_sweep / "results" / "phase_map_summary.nc") as summary:
        assert (summary.n_seeds.values == 2).all()
        # every number carries its unit: the coordinates, and every numeric variable
        for name in summary.coords:
            assert summary[name].attrs.get("units") and summary[name].attrs.get("long_name"), name
        for name, var in summary.data_vars.items():
            assert var.dtype.kind not in "iuf" or var.attrs.get("units"), name
        assert "ensemble_d_r" in summary and summary.attrs["ensemble_sem_method"] == "pooled"
        assert set(np.unique(summary.response.values)) <= {0, 1, 2, 3}
        # one crossover per curve (N, k_n, drag, inflation); the tiny sweep has one phi, so none inside it
        assert summary.p_star.dims == ("n_atoms", "k_n", "drag_ratio", "inflation")
        assert np.isnan(summary.p_star.values).all()
        assert all("pressure point" in str(r) or "no crossover" in str(r) for r in summary.p_star_reason.values.ravel())
    # the rule's threads (2 with --cores 2) are the processes of the joint fits of its 4 points
    assert "joint fits in 2 processes" in (tiny_sweep / "results" / "logs" / "phase_map.log").read_text()
    page = (tiny_sweep / "results" / "report.html").read_text()
    assert len(page) > 10_000
    # the gallery links every run's figure by a path that resolves from the page, labelled with units
    links = re.findall(r'<a href="([^"]+profile\.png)"', page)
    assert len(links) == 8 and all((tiny_sweep / "results" / link).exists() for link in links)
    assert page.count("k_n = 2000 lj pressure") + page.count("k_n = 200000 lj pressure") >= 8
    for name in ("crossover", "phase_map", "ensemble_profiles", "kappa_scatter"):
        for suffix in (".png", ".pdf"):
            assert (tiny_sweep / "results" / (name + suffix)).stat().st_size > 1000, name + suffix


def test_snakemake_report_holds_the_phase_map_and_labelled_run_figures(tiny_sweep):
    snakemake(tiny_sweep, "--configfile", "tiny.yaml", "--report", "results/report.zip")
    with zipfile.ZipFile(tiny_sweep / "results" / "report.zip") as archive:
        names = archive.namelist()
        report_text = "".join(archive.read(n).decode(errors="ignore") for n in names
                              if n.endswith((".html", ".js")))
    for figure in ("crossover.png", "phase_map.png", "ensemble_profiles.png", "kappa_scatter.png"):
        assert any(n.endswith(figure) for n in names), figure
    assert sum(n.endswith("profile.png") for n in names) == 8
    for label in ("Phase map", "Runs", "inflation [%]", "k_n [lj pressure]"):
        assert label in report_text, label


def test_result_records_are_self_describing(tiny_sweep):
    results = sorted((tiny_sweep / "results" / "runs").rglob("result.json"))
    assert len(results) == 8
    for path in results:
        record = json.loads(path.read_text())
        assert record["parameters"]["seed"] in (11, 12)
        assert record["lammps_version"] == installed_lammps_version()
        assert record["fit"]["response"] in ("quasi-elastic", "anomalous", "undetermined")
        assert len(record["profile"]["d_r"]) == len(record["profile"]["r"])
        for side in ("before", "after"):  # which snapshot of each dump was read
            frames = record["profile"]["frames"][side]
            assert (frames["frame"], frames["n_frames"]) == (0, 1) and frames["timestep"] >= 0
        assert record["plasticity"]["d2min_cutoff"] == 2.0
        assert record["plasticity"]["d2min_spheres"] > 0.8 * (record["parameters"]["n_atoms"] - 1)
        assert (path.parent / "profile.png").exists() and (path.parent / "profile.nc").exists()


def test_unchanged_sweep_does_nothing(tiny_sweep):
    assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {}


def test_only_new_points_run(tiny_sweep, tmp_path):
    more = write_config(tmp_path / "more.yaml", sweep={"inflation": [10.0, 20.0, 30.0]})
    assert planned_jobs(tiny_sweep, "--configfile", str(more)) == {
        "inflate": 4, "analyse": 4, "phase_map": 1, "report": 1}
    seeds = write_config(tmp_path / "seeds.yaml", sweep={"seeds": [11, 12, 13]})
    assert planned_jobs(tiny_sweep, "--configfile", str(seeds)) == {
        "pack": 2, "inflate": 4, "analyse": 4, "phase_map": 1, "report": 1}


def planned_outputs(workdir: Path, *args: str) -> list[str]:
    """Every output file a dry run would write."""
    text = snakemake(workdir, "-n", *args).stdout
    return [path.strip() for line in re.findall(r"^\s+output: (.*)$", text, flags=re.M)
            for path in line.split(",")]


def test_protocol_change_adds_runs_and_keeps_the_old_ones(tiny_sweep, tmp_path):
    tighter = write_config(tmp_path / "tighter.yaml", simulation={"force_tolerance": 5.0e-8})
    assert planned_jobs(tiny_sweep, "--configfile", str(tighter)) == {
        "pack": 4, "inflate": 8, "analyse": 8, "phase_map": 1, "report": 1}
    old_root = f"results/runs/protocol~{protocol_id(simulation_defaults())}/"
    new_sim = {**simulation_defaults(), "force_tolerance": 5.0e-8}
    new_root = f"results/runs/protocol~{protocol_id(new_sim)}/"
    outputs = planned_outputs(tiny_sweep, "--configfile", str(tighter))
    run_outputs = [p for p in outputs if p.startswith("results/runs/")]
    assert len(run_outputs) == 4 * 3 + 8 * 2 + 8 * 3
    # no file of the old protocol is rewritten: every run output goes to the new directory
    assert all(p.startswith(new_root) for p in run_outputs) and new_root != old_root
    assert not [p for p in outputs if p.startswith(old_root)]


def test_number_type_of_a_protocol_value_reruns_nothing(tiny_sweep, tmp_path):
    as_int = write_config(tmp_path / "int.yaml", simulation={"gamma_n": 500, "compress_time": 20})
    assert planned_jobs(tiny_sweep, "--configfile", str(as_int)) == {}


def test_a_deleted_per_run_output_is_rebuilt(tiny_sweep, tmp_path):
    run = sorted((tiny_sweep / "results" / "runs").rglob("result.json"))[0].parent
    saved = tmp_path / "saved"
    saved.mkdir()
    names = ("result.json", "profile.png")
    for name in names:
        shutil.copy2(run / name, saved / name)
        (run / name).unlink()
    try:
        assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {
            "analyse": 1, "phase_map": 1, "report": 1}
        (run / "result.json").write_bytes((saved / "result.json").read_bytes())
        assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {
            "analyse": 1, "phase_map": 1, "report": 1}
        # without a phase map, a figure no job needs is still rebuilt
        (tiny_sweep / "results" / "phase_map.nc").rename(saved / "phase_map.nc")
        assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {
            "analyse": 1, "phase_map": 1, "report": 1}
    finally:
        if (saved / "phase_map.nc").exists():
            (saved / "phase_map.nc").rename(tiny_sweep / "results" / "phase_map.nc")
        for name in names:
            shutil.copy2(saved / name, run / name)
    assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {}


def test_bad_extra_points_stop_before_any_job(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    (workdir / "extra.tsv").write_text("n_atoms\tk_n\tphi\tdrag_ratio\tseed\tinflation\n"
                                       "500\t2000\t0.65\t0.0035\t17.7\t10\n")
    config = write_config(workdir / "extra.yaml", extra_points="extra.tsv")
    proc = snakemake(workdir, "-n", "--configfile", str(config), check=False)
    assert proc.returncode != 0
    assert "extra.tsv: line 2, column seed: '17.7' must be an integer" in proc.stdout + proc.stderr
    assert not (workdir / "results").exists()


def test_changes_that_do_not_affect_a_point_do_not_rerun_it(tiny_sweep, tmp_path):
    ranks = write_config(tmp_path / "ranks.yaml", lammps={"ranks": 2, "mpi": "mpirun"})
    assert planned_jobs(tiny_sweep, "--configfile", str(ranks)) == {}
    shells = write_config(tmp_path / "shells.yaml", analysis={"shell_width": 0.8})
    assert planned_jobs(tiny_sweep, "--configfile", str(shells)) == {
        "analyse": 8, "phase_map": 1, "report": 1}


def test_sigkill_half_way_then_rerun_finishes_without_touching_finished_outputs(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    shutil.copy(TINY, workdir / "tiny.yaml")
    cmd = [sys.executable, "-m", "snakemake", "--profile", "profiles/local", "--configfile", "tiny.yaml"]
    proc = subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    runs = workdir / "results" / "runs"
    deadline = time.time() + 600
    try:
        while time.time() < deadline and proc.poll() is None:
            if len(list(runs.rglob("result.json"))) >= 3:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the sweep finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    finished = sorted(runs.rglob("result.json"))
    assert 3 <= len(finished) < 8
    before = checksums([p for r in finished for p in (r, r.parent / "profile.nc", r.parent / "run.json")])
    snakemake(workdir, "--configfile", "tiny.yaml")
    assert checksums(before) == before
    assert len(list(runs.rglob("result.json"))) == 8
    assert (workdir / "results" / "phase_map.nc").exists()
    assert planned_jobs(workdir, "--configfile", "tiny.yaml") == {}


def test_failed_lammps_run_fails_its_job_only(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    config = write_config(workdir / "two.yaml", sweep={"k_n": [2000.0]})
    root = f"results/runs/protocol~{protocol_id(simulation_defaults())}"
    packs = [f"{root}/n_atoms~500/k_n~2000/phi~0.6500/drag_ratio~0.0035/seed~{s}/pack/pack.json"
             for s in (11, 12)]
    snakemake(workdir, *packs, "--configfile", "two.yaml")
    broken = workdir / Path(packs[0]).parent / "state.data"
    broken.write_text("this is not a LAMMPS data file\n")
    proc = snakemake(workdir, "--configfile", str(config), "--keep-going", check=False)
    assert proc.returncode != 0
    failed = workdir / Path(packs[0]).parent.parent
    for inflation in ("10.00", "30.00"):
        log = (failed / f"inflation~{inflation}" / "log.lammps").read_text()
        assert "ERROR" in log
        assert "ERROR" in (failed / f"inflation~{inflation}" / "inflate.log").read_text()
        assert not (failed / f"inflation~{inflation}" / "result.json").exists()
    with xr.open_dataset(workdir / "results" / "phase_map.partial.nc") as ds:
        assert ds.attrs["incomplete"] == "true"
        missing = json.loads(ds.attrs["missing_runs"])
        assert len(missing) == 2 and all("seed~11" in m for m in missing)
        assert list(ds.seed.values) == [12]
        assert json.loads(ds.attrs["stale_analyses"]) == {}
        assert np.isfinite(ds.kappa.values).all()
    assert not (workdir / "results" / "phase_map.nc").exists()


def test_runs_command_names_the_workflow_files(tiny_sweep):
    kappamap = Path(sys.executable).parent / "kappamap"
    out = subprocess.run([str(kappamap), "runs", "--configfile", str(TINY)], capture_output=True, text=True,
                         check=True)
    listed = sorted(out.stdout.split())
    made = sorted(str(p.relative_to(tiny_sweep)) for p in (tiny_sweep / "results" / "runs").rglob("result.json"))
    assert listed == made


def test_a_second_sweep_in_the_same_directory_is_refused(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    shutil.copy(TINY, workdir / "tiny.yaml")
    cmd = [sys.executable, "-m", "snakemake", "--profile", "profiles/local", "--configfile", "tiny.yaml"]
    first = subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
    guard = workdir / ".snakemake" / "kappamap.lock"
    try:
        deadline = time.time() + 300
        while time.time() < deadline and first.poll() is None:
            if guard.exists() and guard.read_text().strip() == str(first.pid):
                break
            time.sleep(0.2)
        assert first.poll() is None, "the first sweep ended before it could be raced"
        second = snakemake(workdir, "--configfile", "tiny.yaml", check=False)
        assert first.poll() is None, "the first sweep ended during the check"
        assert second.returncode != 0
        assert f"another kappamap sweep (pid {first.pid}) is running" in second.stdout + second.stderr
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()


def test_jobs_carry_their_expected_cost_as_priority(tmp_path):
    """Each pack job's priority is the expected seconds of it and its inflations, each
    inflate job's its own (kappamap.sweep.expected_seconds): the longest chains start first."""
    from kappamap.sweep import expected_seconds

    workdir = make_copy(tmp_path / "wf")
    config = write_config(tmp_path / "c.yaml", sweep={"phi": [0.63, 0.70], "seeds": [11], "n_seeds": 0})
    text = snakemake(workdir, "-n", "--configfile", str(config)).stdout
    jobs = re.findall(r"rule (pack|inflate):.*?wildcards: point=(\S+?)(?:, inflation=(\S+))?\n\s+priority: (\S+)",
                      text, flags=re.S)
    assert len(jobs) == 4 + 8
    for rule, point, inflation, priority in jobs:
        values = dict(part.split("~") for part in point.split("/"))
        n, k_n, phi = int(values["n_atoms"]), float(values["k_n"]), float(values["phi"])
        if rule == "pack":
            expected = expected_seconds(n, k_n, phi) + sum(expected_seconds(n, k_n, phi, i) for i in (10.0, 30.0))
        else:
            expected = expected_seconds(n, k_n, phi, float(inflation))
        assert float(priority) == pytest.approx(expected, rel=1e-9), (rule, point, inflation)
    packs = {p: float(pr) for r, p, _, pr in jobs if r == "pack"}
    for k_n in ("2000", "200000"):
        near, far = (packs[f"n_atoms~500/k_n~{k_n}/phi~{phi}/drag_ratio~0.0035/seed~11"] for phi in ("0.6300", "0.7000"))
        assert near > far  # nearer jamming first


def test_size_scaling_joins_the_dag_from_three_sizes(tmp_path):
    """Three sizes N add the size_scaling job; two do not (kappamap.sizescaling.MIN_SIZES)."""
    workdir = make_copy(tmp_path / "wf")
    three = write_config(workdir / "three.yaml", sweep={"n_atoms": [300, 400, 500]})
    assert planned_jobs(workdir, "--configfile", str(three)).get("size_scaling") == 1
    two = write_config(workdir / "two.yaml", sweep={"n_atoms": [400, 500]})
    assert "size_scaling" not in planned_jobs(workdir, "--configfile", str(two))


# Three sizes on one fixed-pressure curve: phi grows with N (one phi per size, as in
# config/size-pressure.yaml), 6 packings of at most 700 spheres, one inflation.
PRESSURE_PHIS = {500: 0.65, 600: 0.655, 700: 0.66}


def write_pressure_config(workdir: Path, name: str, curves: str) -> Path:
    """A tiny size study at fixed pressure (grid: N = 500; the other sizes are extra points)."""
    rows = ["n_atoms\tk_n\tphi\tdrag_ratio\tseed\tinflation"]
    rows += [f"{n}\t2000\t{phi}\t0.0035\t{seed}\t30" for n, phi in PRESSURE_PHIS.items() if n != 500
             for seed in (11, 12)]
    (workdir / "pressure_points.tsv").write_text("\n".join(rows) + "\n")
    return write_config(workdir / name, sweep={"n_atoms": [500], "k_n": [2000.0], "phi": [0.65],
                                               "inflation": [30.0]},
                        extra_points="pressure_points.tsv", size_scaling={"curves": curves})


def size_scaling_file(workdir: Path) -> dict:
    """What results/size_scaling.nc says about its curves."""
    with xr.open_dataset(workdir / "results" / "size_scaling.nc") as ds:
        assert all(ds[c].attrs.get("units") for c in ds.coords), {c: ds[c].attrs for c in ds.coords}
        assert all(v.attrs.get("units") for v in ds.data_vars.values() if v.dtype.kind in "iuf")
        return {"curves": ds.attrs["curves"], "dims": set(ds.dims),
                "phi": ds["phi"].values.ravel().tolist(), "n_atoms": ds["n_atoms"].values.tolist(),
                "n_sizes": ds["n_sizes"].values.ravel().tolist()}


@pytest.fixture(scope="module")
def pressure_sweep(tmp_path_factory):
    """(workdir, what size_scaling.nc said) after the whole tiny fixed-pressure study."""
    workdir = make_copy(tmp_path_factory.mktemp("pressure"))
    config = write_pressure_config(workdir, "pressure.yaml", "fixed-pressure")
    snakemake(workdir, "--configfile", str(config))
    return workdir, size_scaling_file(workdir)


def test_size_scaling_curves_reach_size_scaling_nc(pressure_sweep):
    """config size_scaling.curves = fixed-pressure: the rule joins the one phi of every size into one
    curve; size_scaling.nc says so, has no phi dimension and keeps each size's phi."""
    _, made = pressure_sweep
    assert made["curves"] == "fixed-pressure"
    assert "phi" not in made["dims"]
    assert made["n_atoms"] == list(PRESSURE_PHIS)
    assert made["phi"] == pytest.approx(list(PRESSURE_PHIS.values()))
    assert made["n_sizes"] == [3]


def test_changing_size_scaling_curves_reruns_only_the_size_scaling(pressure_sweep):
    workdir, _ = pressure_sweep
    fixed_phi = write_pressure_config(workdir, "fixed_phi.yaml", "fixed-phi")
    fixed_pressure = workdir / "pressure.yaml"
    assert planned_jobs(workdir, "--configfile", str(fixed_pressure)) == {}
    assert planned_jobs(workdir, "--configfile", str(fixed_phi)) == {"size_scaling": 1}
    runs = sorted((workdir / "results" / "runs").rglob("*.json"))
    before = checksums([*runs, workdir / "results" / "phase_map_summary.nc"])
    snakemake(workdir, "--configfile", str(fixed_phi))
    assert checksums(before.keys()) == before  # no run record and no summary rewritten
    per_phi = size_scaling_file(workdir)
    # fixed phi: one curve per phi, each with one size
    assert per_phi["curves"] == "fixed-phi" and "phi" in per_phi["dims"]
    assert per_phi["phi"] == pytest.approx(sorted(PRESSURE_PHIS.values()))
    assert per_phi["n_sizes"] == [1, 1, 1]
    assert planned_jobs(workdir, "--configfile", str(fixed_phi)) == {}
    assert planned_jobs(workdir, "--configfile", str(fixed_pressure)) == {"size_scaling": 1}


def test_fixed_pressure_curves_with_two_phis_at_a_size_stop_before_any_job(tmp_path):
    workdir = make_copy(tmp_path / "wf")
    config = write_pressure_config(workdir, "two.yaml", "fixed-pressure")
    bad = yaml.safe_load(config.read_text())
    bad["sweep"]["phi"] = [0.65, 0.66]
    config.write_text(yaml.safe_dump(bad))
    proc = snakemake(workdir, "-n", "--configfile", str(config), check=False)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "size_scaling.curves = fixed-pressure" in text
    assert "n_atoms = 500, k_n = 2000, drag_ratio = 0.0035, inflation = 30 has phi = 0.65, 0.66" in text
    assert not (workdir / "results").exists()
    # the same sweep with fixed-phi curves is a valid plan
    bad["size_scaling"]["curves"] = "fixed-phi"
    config.write_text(yaml.safe_dump(bad))
    assert planned_jobs(workdir, "--configfile", str(config)).get("size_scaling") == 1


def _metadata_with_digest(workdir: Path, digest: str) -> list[Path]:
    """Snakemake's records of the outputs whose params hold ``digest``."""
    found = []
    for path in (workdir / ".snakemake" / "metadata").iterdir():
        if digest in "".join(json.loads(path.read_text()).get("params") or []):
            found.append(path)
    return found


def test_a_change_of_the_analysis_code_reruns_the_analyses_not_lammps(tiny_sweep):
    """Outputs made by other analysis or aggregation code (their recorded ``code`` param
    differs from the installed package's digest) are made again; LAMMPS runs are not."""
    from kappamap.codedigest import aggregation_digest, analysis_digest

    result = sorted((tiny_sweep / "results" / "runs").rglob("result.json"))[0]
    record = json.loads(result.read_text())
    assert record["analysis_digest"] == analysis_digest()
    with xr.open_dataset(tiny_sweep / "results" / "phase_map.nc") as ds:
        assert ds.attrs["aggregation_digest"] == aggregation_digest()
        assert set(ds["analysis_digest"].values.ravel()) <= {analysis_digest(), ""}
    analysed = _metadata_with_digest(tiny_sweep, analysis_digest())
    aggregated = _metadata_with_digest(tiny_sweep, aggregation_digest())
    # profile.nc, result.json and profile.png of 8 runs; phase map, summary, report outputs
    assert len(analysed) == 8 * 3 and len(aggregated) >= 3
    one_run = [p for p in analysed if str(result.parent.relative_to(tiny_sweep)) in
               json.loads(p.read_text())["shellcmd"] and "result.json" in json.loads(p.read_text())["shellcmd"]]
    saved = {p: p.read_text() for p in analysed + aggregated}
    try:
        for path in one_run:  # as if an older analysis had made this run's files
            path.write_text(saved[path].replace(analysis_digest(), "0" * 12))
        assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {
            "analyse": 1, "phase_map": 1, "report": 1}
        for path in one_run:
            path.write_text(saved[path])
        for path in aggregated:
            path.write_text(saved[path].replace(aggregation_digest(), "0" * 12))
        assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {"phase_map": 1, "report": 1}
    finally:
        for path, text in saved.items():
            path.write_text(text)
    assert planned_jobs(tiny_sweep, "--configfile", "tiny.yaml") == {}


def test_results_copied_without_metadata_are_not_mapped_with_other_analysis_code(tiny_sweep, tmp_path):
    """Without Snakemake's metadata (results copied from elsewhere) the params trigger cannot see
    that a run was analysed by other code: the phase map refuses the record, says how to refit, and
    the partial map leaves it out; --forcerun analyse is the refit (all 8 analyses, no LAMMPS)."""
    from kappamap.codedigest import analysis_digest

    workdir = make_copy(tmp_path / "wf")
    shutil.copy(tiny_sweep / "tiny.yaml", workdir / "tiny.yaml")
    shutil.copytree(tiny_sweep / "results", workdir / "results")  # copy2: the files keep their times
    assert not (workdir / ".snakemake").exists()
    result = sorted((workdir / "results" / "runs").rglob("result.json"))[0]
    record = json.loads(result.read_text())
    record["analysis_digest"] = "0" * 12  # as if an older analysis code had made this run's result
    result.write_text(json.dumps(record))  # newer than the phase map: it is rebuilt
    assert planned_jobs(workdir, "--configfile", "tiny.yaml") == {"phase_map": 1, "report": 1}
    proc = snakemake(workdir, "--configfile", "tiny.yaml", check=False)
    assert proc.returncode != 0
    log = (workdir / "results" / "logs" / "phase_map.log").read_text()
    assert "1 of 8 run records were analysed by other analysis code" in log
    assert analysis_digest() in log and "0" * 12 in log and "--forcerun analyse" in log
    with xr.open_dataset(workdir / "results" / "phase_map.partial.nc") as ds:
        stale = json.loads(ds.attrs["stale_analyses"])
        assert list(stale.values()) == ["0" * 12] and Path(next(iter(stale))) == result.parent
        assert int(np.isfinite(ds.kappa.values).sum()) == 7
    assert planned_jobs(workdir, "--configfile", "tiny.yaml", "--forcerun", "analyse") == {
        "analyse": 8, "phase_map": 1, "report": 1}


def test_a_raised_step_limit_reruns_only_the_relaxations_that_reached_the_old_one(tmp_path):
    """Step limits bound the work, not the physics: they are not in the fingerprint; raising one
    reruns exactly the relaxations that stopped at the old limit, in the same directory, and a
    relaxation that converged never runs again for a changed limit (damped MD, real LAMMPS)."""
    workdir = make_copy(tmp_path / "wf")
    capped = write_config(workdir / "capped.yaml", sweep={"k_n": [2000.0]},
                          simulation={"protocol": "damped-md", "max_steps_inflate": 50})
    snakemake(workdir, "--configfile", str(capped))
    sim = {**simulation_defaults(), "protocol": "damped-md", "max_steps_inflate": 50}
    root = workdir / f"results/runs/protocol~{protocol_id(sim)}"
    runs = sorted(root.rglob("run.json"))
    assert len(runs) == 4
    for run in runs:
        record = json.loads(run.read_text())
        assert record["pack"]["converged"] and not record["inflation"]["converged"]
        assert record["inflation"]["stop_reason"] == "step limit" and record["inflation"]["max_steps"] == 50
    packs = sorted(root.rglob("pack.json"))
    kept = checksums(packs + [p.parent / "state.dump" for p in packs])

    raised = write_config(workdir / "raised.yaml", sweep={"k_n": [2000.0]},
                          simulation={"protocol": "damped-md", "max_steps_inflate": 1_000_000})
    assert protocol_id({**sim, "max_steps_inflate": 1_000_000}) == protocol_id(sim)
    assert planned_jobs(workdir, "--configfile", str(raised)) == {
        "inflate": 4, "analyse": 4, "phase_map": 1, "report": 1}
    outputs = [p for p in planned_outputs(workdir, "--configfile", str(raised)) if p.startswith("results/runs/")]
    assert outputs and all(p.startswith(str(root.relative_to(workdir))) for p in outputs)
    # the packings converged: a new packing limit asks nothing of them
    more_pack = write_config(workdir / "pack.yaml", sweep={"k_n": [2000.0]},
                             simulation={"protocol": "damped-md", "max_steps_inflate": 50,
                                         "max_steps_pack": 3_000_000})
    assert planned_jobs(workdir, "--configfile", str(more_pack)) == {}

    snakemake(workdir, "--configfile", str(raised))
    assert checksums(kept) == kept
    for run in runs:
        record = json.loads(run.read_text())
        assert record["inflation"]["converged"] and record["inflation"]["max_steps"] == 1_000_000
    # converged now: neither a lower nor a higher limit runs them again
    for limit in (50, 5_000_000):
        other = write_config(workdir / f"other{limit}.yaml", sweep={"k_n": [2000.0]},
                             simulation={"protocol": "damped-md", "max_steps_inflate": limit})
        assert planned_jobs(workdir, "--configfile", str(other)) == {}


def test_a_changed_fire_iteration_limit_reruns_nothing_that_converged(tiny_sweep, tmp_path):
    more = write_config(tmp_path / "more.yaml", simulation={"fire": {"max_iterations": 3_000_000}})
    assert planned_jobs(tiny_sweep, "--configfile", str(more)) == {}
