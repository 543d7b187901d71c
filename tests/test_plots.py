"""Fit-checking figures (kappamap.plots, kappamap.report) on synthetic profiles with a known answer."""

import numpy as np
import pytest
import xarray as xr

from kappamap.fit import fit_dataset, fit_joint
from kappamap.fit.search import shell_basis
from kappamap.phasemap import build_phase_map, build_summary, fit_point
from kappamap.plots import plot_ensemble, plot_run
from kappamap.report import ensemble_profiles_figure, html_report, kappa_scatter_figure, phase_map_figure
from test_ensemble_fit import R, R_IN, R_OUT, amp_of, correlated_cov, record, shell_moments


def _profile_ds(kappa2, seed=0):
    rng = np.random.default_rng(seed)
    mean, r_mean, r_std = shell_moments(kappa2, amp_of(kappa2))
    sem = 2e-3 / R
    y = mean + sem * rng.standard_normal(R.shape)
    return xr.Dataset({"d_r": ("r", y), "d_r_sem": ("r", sem), "count": ("r", np.full(R.shape, 200)),
                       "r_mean": ("r", r_mean), "r_std": ("r", r_std)},
                      coords={"r": R}, attrs={"r_out": R_OUT, "r_in": R_IN})


def _labelled_with_units(ax):
    return "[" in ax.get_xlabel() and "]" in ax.get_xlabel() and "[" in ax.get_ylabel()


def test_run_figure_residuals_and_ratio_are_the_fit():
    ds = _profile_ds(0.25)
    fit = fit_dataset(ds)
    fig = plot_run(ds, fit, title="synthetic")
    ax_d, ax_res, ax_ratio, ax_r2 = fig.axes[:4]
    for ax in (ax_d, ax_res, ax_ratio, ax_r2):
        assert _labelled_with_units(ax), ax.get_title()
    r, sp = ds.r_mean.values, ds.r_std.values
    d, e = ds.d_r.values, ds.d_r_sem.values
    # residual panel: (d - shell model) / sem for both models, recomputed here
    want_c = (d - fit.amplitude_classical * shell_basis(r, sp, 0.0, R_OUT)) / e
    want_s = (d - fit.amplitude * shell_basis(r, sp, fit.kappa2, R_OUT)) / e
    got = [np.asarray(line.get_ydata()) for line in ax_res.get_lines() if len(line.get_ydata()) == len(R)]
    assert len(got) == 2
    np.testing.assert_allclose(got[0], want_c, rtol=1e-10)
    np.testing.assert_allclose(got[1], want_s, rtol=1e-10)
    # screened truth: the classical residuals are structured, the screened ones are noise
    assert np.sum(want_c**2) > 3 * np.sum(want_s**2)
    assert abs(np.mean(want_s**2) - 1.0) < 0.8
    # the ratio view has the classical line at exactly 1
    assert any(np.allclose(line.get_ydata(), 1.0) for line in ax_ratio.get_lines())
    texts = " ".join(t.get_text() for a in fig.axes for t in a.texts)
    assert "anomalous" in texts and "interval" in texts


def test_ensemble_figure_has_one_curve_pair_per_seed():
    dss = [_profile_ds(0.25, seed=s) for s in range(3)]
    profiles = [{"r": d.r.values, "r_mean": d.r_mean.values, "r_std": d.r_std.values, "d_r": d.d_r.values,
                 "d_r_sem": d.d_r_sem.values, "r_out": R_OUT, "r_in": R_IN} for d in dss]
    records = [record(s, p["d_r"], p["d_r_sem"], p["r_mean"], p["r_std"]) for s, p in enumerate(profiles)]
    fit = fit_point(records)
    fig = plot_ensemble(profiles, fit, seeds=[0, 1, 2])
    ax_d, ax_res = fig.axes[:2]
    for ax in fig.axes[:4]:
        assert _labelled_with_units(ax)
    assert len([line for line in ax_d.get_lines() if len(line.get_xdata()) == 400]) == 2 * 3
    assert len([line for line in ax_res.get_lines() if len(line.get_ydata()) == len(R)]) == 2 * 3
    # a seed left out of the joint fit is drawn without curves
    bad = dict(profiles[1], d_r=np.full(len(R), np.nan))
    fit2 = fit_joint([], R_OUT, R_IN)
    fig2 = plot_ensemble([profiles[0], bad], fit2)
    assert fig2.axes[0].get_lines() == [] or all(len(line.get_xdata()) != 400 for line in fig2.axes[0].get_lines())


@pytest.fixture(scope="module")
def summary_and_map():
    rng = np.random.default_rng(5)
    records = []
    for k_n, k2, responses in ((1000.0, 0.25, ("anomalous", "anomalous")),
                               (2000.0, 0.0, ("quasi-elastic", "fast-decay"))):
        mean, r_mean, r_std = shell_moments(k2, amp_of(k2))
        sem = 2e-4 / R
        cov = correlated_cov(sem)
        for s, resp in enumerate(responses):
            rec = record(s, mean + np.linalg.cholesky(cov) @ rng.standard_normal(R.shape), sem, r_mean, r_std,
                         cov=cov, response=resp, k_n=k_n)
            rec.update(lammps_version="test", healthy=True, run_dir="")
            rec["inflation"].update(steps=10)
            rec["fit"].update(kappa=0.5, kappa2=0.25)
            records.append(rec)
    return build_summary(records), build_phase_map(records)


def test_report_figures_show_classes_and_intervals(summary_and_map, tmp_path):
    summary, phase_map = summary_and_map
    fig = phase_map_figure(summary)
    text = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "anomalous" in text and "quasi-elastic" in text and "fast-decay 0.5" in text
    assert "[" in text  # kappa interval
    ens = ensemble_profiles_figure(summary)
    assert len(ens.axes) == 4 and all(_labelled_with_units(ax) for ax in ens.axes)
    scatter = kappa_scatter_figure(phase_map, summary)
    for f, name in ((fig, "pm"), (ens, "ens"), (scatter, "sc")):
        f.savefig(tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").stat().st_size > 5000
    page = html_report(summary, phase_map, [tmp_path / "pm.png"], "rule")
    assert "kappa_lo" in page and "fast_decay_fraction" in page
    # the crossover of each of the fixture's 2 curves, with its unit
    crossover = page.split("Crossover pressure P*/k_n of every curve")[1].split("</table>")[0]
    assert crossover.count("<tr>") == 1 + 2 and "p_star_lo" in crossover and "dimensionless" in crossover


def test_log_axes_spanning_about_a_decade_have_readable_minor_labels():
    # the N = 20000 replica's two pressures span 1.04 decades: matplotlib then labels minor ticks
    # (3e-4, 4e-4, 6e-4, 2e-3, 3e-3), which overlapped at the default size
    from pathlib import Path

    from kappamap.report import crossover_figure

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "size-n20000-replica"
    summary = xr.open_dataset(folder / "phase_map_summary.nc")
    fig = crossover_figure(summary)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    for ax in fig.axes:
        boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels(minor=True) + ax.get_xticklabels()
                 if t.get_text() and t.get_visible()
                 and ax.get_xlim()[0] <= t.get_position()[0] <= ax.get_xlim()[1]]
        assert len(boxes) >= 3
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                assert not a.overlaps(b), "tick labels overlap"


def test_crossover_curves_are_told_apart_and_never_wear_a_class_colour():
    # the size study's 20 curves: each curve's marker and colour pair is its own, no curve colour is a
    # class colour (a purple curve read as "fast-decay" by the class legend), and the class legend
    # sits on the kappa panel, where the marker fill is the class
    from pathlib import Path

    from matplotlib.colors import to_rgba

    from kappamap.report import RESPONSE_COLOURS, crossover_figure

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "size-scaling"
    fig = crossover_figure(xr.open_dataset(folder / "phase_map_summary.nc"))
    ax_kappa, _, ax_frac = fig.axes[:3]
    curves = [(to_rgba(line.get_color()), line.get_marker()) for line in ax_frac.get_lines() if line.get_label()[:2] == "N "]
    assert len(curves) == 20 and len(set(curves)) == 20
    class_colours = {to_rgba(c) for c in RESPONSE_COLOURS.values()}
    assert not {colour for colour, _ in curves} & class_colours
    assert "class" in ax_kappa.get_legend().get_title().get_text()
    assert [t.get_text() for t in ax_frac.get_legend().get_texts()][0].startswith("N ")


def test_ratio_panel_shows_every_point_or_marks_it_off_scale():
    """The d_r / d_classical limits take in every point's central value (curves sampled far more
    densely must not push the points out); only a far outlier is drawn as a triangle on the edge."""
    from matplotlib.figure import Figure

    from kappamap.plots import set_ratio_limits

    r = np.arange(1.0, 11.0)
    values = np.array([0.5, 0.9, 2.6, -0.3, 1.2, -0.9, 1.7, 0.8, 1.1, 400.0])  # last: next to a node
    fig = Figure()
    ax = fig.subplots()
    ax.errorbar(r, values, yerr=np.full(r.shape, 3.0), fmt="o")
    ax.plot(np.linspace(1, 11, 400), np.linspace(0.8, 1.45, 400))  # a screened/classical curve
    ax.axhline(1.0)
    off = set_ratio_limits(ax)
    lo, hi = ax.get_ylim()
    assert off == 1
    assert lo <= values[:-1].min() and hi >= values[:-1].max()  # every other marker in view
    assert hi < 10  # the outlier does not stretch the axis
    edge = [line for line in ax.get_lines() if line.get_marker() == "^"]
    assert len(edge) == 1 and edge[0].get_xdata()[0] == r[-1] and edge[0].get_ydata()[0] == hi
    # without an outlier nothing is marked, and the curve stays in view too
    fig2 = Figure()
    ax2 = fig2.subplots()
    ax2.errorbar(r[:3], [1.0, 1.05, 0.95], yerr=[0.01] * 3, fmt="o")
    ax2.plot([1, 11], [0.7, 1.6])
    assert set_ratio_limits(ax2) == 0
    lo2, hi2 = ax2.get_ylim()
    assert lo2 <= 0.7 and hi2 >= 1.6


def test_narrow_log_axes_label_ticks_with_plain_numbers_that_are_the_tick_positions():
    # the N = 42876 replica's pressures span 5 %: matplotlib's log labels were "3.55 x 10^-1"
    from pathlib import Path

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from kappamap.report import kappa_scatter_figure

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "size-n42876-replica"
    fig = kappa_scatter_figure(xr.open_dataset(folder / "phase_map.nc"), xr.open_dataset(folder / "phase_map_summary.nc"))
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    for ax in fig.axes[:2]:  # pressure and damping ratio: log axes
        assert ax.get_xscale() == "log"
        lo, hi = ax.get_xlim()
        labels = [t for t in ax.get_xticklabels(minor=True) + ax.get_xticklabels()
                  if t.get_text() and lo <= t.get_position()[0] <= hi]
        assert len(labels) >= 3
        for t in labels:
            assert "times" not in t.get_text() and "^" not in t.get_text()
            assert float(t.get_text()) == pytest.approx(t.get_position()[0], rel=1e-3)
        boxes = [t.get_window_extent(renderer) for t in labels]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                assert not a.overlaps(b), "tick labels overlap"


def test_kappa_panels_plot_the_signed_kappa_so_fast_decay_fits_read_negative():
    # the stiff case's new packings at N = 42876, +30 %: a joint fit on the fast-decay side (kappa2 < 0)
    # whose unsigned kappa and interval are positive; plotted unsigned it read as screened
    from pathlib import Path

    from kappamap.report import crossover_figure, kappa_scatter_figure, signed_kappa, signed_kappa_interval

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "size-n42876-stiff-replica"
    summary = xr.open_dataset(folder / "phase_map_summary.nc")
    phase_map = xr.open_dataset(folder / "phase_map.nc")
    k2 = summary.kappa2.values.ravel()
    assert (k2 < 0).any() and (k2 > 0).any()
    expected = np.sort(signed_kappa(k2))
    lo, hi = (np.asarray(v).ravel() for v in signed_kappa_interval(summary))
    assert np.all(lo <= signed_kappa(k2) + 1e-12)
    assert np.all(hi >= signed_kappa(k2) - 1e-12)
    assert np.all(np.sign(lo[k2 < 0]) <= 0) and np.all(hi[k2 < 0] < 0)  # the fast-decay interval is below 0

    def drawn(ax):  # y of every errorbar marker on the panel
        return np.sort(np.concatenate([np.asarray(c.lines[0].get_ydata(), dtype=float) for c in ax.containers]))

    ax_kappa = crossover_figure(summary).axes[0]
    assert np.allclose(drawn(ax_kappa), expected)
    ax_scatter = kappa_scatter_figure(phase_map, summary).axes[0]
    assert np.allclose(drawn(ax_scatter), expected)
    # the seeds' dots too: as many below 0 as runs with kappa2 < 0
    dots = np.concatenate([c.get_offsets()[:, 1] for c in ax_scatter.collections if len(c.get_offsets())
                           and c.get_alpha() == 0.5])
    runs_k2 = phase_map.kappa2.values.ravel()
    assert (dots < 0).sum() == (runs_k2[np.isfinite(runs_k2)] < 0).sum()
    # the phase map's cell text: the fast-decay point's signed kappa and interval are negative
    from kappamap.report import phase_map_figure

    texts = [t.get_text() for ax in phase_map_figure(summary).axes for t in ax.texts]
    fast = [t for t in texts if f"signed kappa = {expected[0]:.3g}" in t]
    assert len(fast) == 1 and f"[{lo[k2 < 0][0]:.3g}, {hi[k2 < 0][0]:.3g}]" in fast[0]
    # a table without the signed kappa2 ends mirrors the unsigned ones onto the branch
    old = {"kappa_lo": summary.kappa_lo.values.ravel(), "kappa_hi": summary.kappa_hi.values.ravel(), "kappa2": k2}
    lo_old, hi_old = signed_kappa_interval(old)
    assert np.all(hi_old[k2 < 0] < 0) and np.allclose(lo_old[k2 > 0], old["kappa_lo"][k2 > 0])


def test_anomalous_fraction_panel_marks_one_runs_measured_false_rate_at_the_figures_size():
    # the fraction of seeds called anomalous is a single-run statistic: a classical response gives the
    # single-run rule's false-anomalous rate, measured on real-noise nulls at that N, not 0
    import copy
    from pathlib import Path

    from kappamap.report import NULL_KINDS, crossover_figure, load_calibration

    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "default-sweep"
    summary = xr.open_dataset(folder / "phase_map_summary.nc")
    (n_atoms,) = summary.n_atoms.values
    cal = load_calibration()
    at = cal["rules"]["single run"][str(int(n_atoms))]
    rates = [at[k]["false_anomalous"]["count"] / at[k]["false_anomalous"]["n"] for k, _ in NULL_KINDS if k in at]
    assert len(rates) >= 3

    def band(fig):
        ax_frac = fig.axes[2]
        dashed = [line for line in ax_frac.get_lines() if line.get_linestyle() == "--"]
        spans = [p for p in ax_frac.patches if p.get_alpha() == 0.2]
        return dashed, spans, " ".join(t.get_text() for t in ax_frac.texts)

    dashed, spans, text = band(crossover_figure(summary))
    assert len(dashed) == 1 and np.allclose(dashed[0].get_ydata(), max(rates))
    (span,) = spans
    assert np.isclose(span.get_y(), min(rates)) and np.isclose(span.get_y() + span.get_height(), max(rates))
    assert f"{100 * max(rates):.1f} %" in dashed[0].get_label() and "no false-anomalous" not in text
    # the numbers follow the calibration it is given
    changed = copy.deepcopy(cal)
    changed["rules"]["single run"][str(int(n_atoms))]["seed_scatter"]["false_anomalous"] = {"count": 30, "n": 100}
    assert np.allclose(band(crossover_figure(summary, changed))[0][0].get_ydata(), 0.3)
    # a size without a calibration gets no band, and the panel says so
    missing = copy.deepcopy(cal)
    del missing["rules"]["single run"][str(int(n_atoms))]
    dashed, spans, text = band(crossover_figure(summary, missing))
    assert not dashed and not spans and f"no false-anomalous rate measured at N = {int(n_atoms)}" in text


def test_a_sweep_none_of_whose_runs_converged_still_gets_its_summary_and_figures(tmp_path):
    """Every run left out (stopped at its step limit): the summary keeps the crossover variables of
    every curve (NaN, with the reason) and every figure and the report are made."""
    from kappamap.report import crossover_figure

    rng = np.random.default_rng(7)
    records = []
    mean, r_mean, r_std = shell_moments(0.0, amp_of(0.0))
    sem = 2e-4 / R
    for k_n in (1000.0, 2000.0):
        for s in range(3):
            rec = record(s, mean + sem * rng.standard_normal(R.shape), sem, r_mean, r_std, k_n=k_n)
            rec.update(lammps_version="test", healthy=True, run_dir="", converged=False)
            rec["inflation"].update(steps=50, converged=False, stop_reason="step limit")
            records.append(rec)
    summary, phase_map = build_summary(records), build_phase_map(records)
    assert summary["p_star"].isnull().all() and (summary["p_star_runs"] == 0).all()
    assert all("no run of the curve is fitted" in str(v) for v in summary["p_star_reason"].values.ravel())
    figures = {"crossover": crossover_figure(summary), "map": phase_map_figure(summary),
               "ensembles": ensemble_profiles_figure(summary), "scatter": kappa_scatter_figure(phase_map, summary)}
    for name, fig in figures.items():
        fig.savefig(tmp_path / f"{name}.png")
    page = html_report(summary, phase_map, [tmp_path / "crossover.png"], "rule")
    left_out = page.split("Runs left out of the joint fits")[1].split("</ul>")[0]
    assert left_out.count("<li>") == 6 and "step limit" in left_out
    crossover = page.split("Crossover pressure P*/k_n of every curve")[1].split("</table>")[0]
    assert crossover.count("<tr>") == 1 + 2 and crossover.count("no run of the curve is fitted") == 2
    # the coordinate columns say their units
    head = crossover.split("</tr>")[0]
    assert "k_n<br><small>lj pressure</small>" in head and "inflation<br><small>percent</small>" in head


def test_an_adapter_that_fails_says_why_in_its_log(tmp_path):
    """An uncaught exception of a script that logs with log_to_file is in its log file."""
    import subprocess
    import sys

    log = tmp_path / "adapter.log"
    code = ("from kappamap.logs import log_to_file\n"
            f"log_to_file({str(log)!r}, 'kappamap.test')\n"
            "raise ValueError('the reason')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 1 and "ValueError: the reason" in proc.stderr
    text = log.read_text()
    assert "failed: ValueError: the reason" in text and "Traceback" in text
