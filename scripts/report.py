"""Adapter: phase-map figures (PNG and PDF), the per-run gallery and the HTML report (rule report)."""

from pathlib import Path

import xarray as xr

from kappamap.logs import log_to_file
from kappamap.report import (
    CLASSIFICATION_RULE,
    crossover_figure,
    ensemble_profiles_figure,
    html_report,
    kappa_scatter_figure,
    phase_map_figure,
    run_gallery,
    save_figure,
)

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.report")
with xr.open_dataset(sm.input.phase_map) as phase_map, xr.open_dataset(sm.input.summary) as summary:
    # each run's figure sits in its run directory, which the phase map records
    gallery = run_gallery(phase_map, Path(sm.output.html).parent)
    figures = {sm.output.crossover: crossover_figure(summary),
               sm.output.figure: phase_map_figure(summary),
               sm.output.ensembles: ensemble_profiles_figure(summary),
               sm.output.scatter: kappa_scatter_figure(phase_map, summary)}
    for (png, fig), pdf in zip(figures.items(), sm.output.pdfs):
        save_figure(fig, png)
        save_figure(fig, pdf)
    page = html_report(summary, phase_map, list(figures), CLASSIFICATION_RULE, gallery=gallery)
Path(sm.output.html).write_text(page)
log.info("wrote %s, %d figures (PNG and PDF) and a gallery of %d runs", sm.output.html, len(figures), len(gallery))
