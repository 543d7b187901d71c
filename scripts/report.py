"""Adapter: phase-map figures (PNG and PDF), the per-run gallery and the HTML report (rule report)."""

import json
import os
from pathlib import Path

import xarray as xr

from kappamap.analysis import run_title
from kappamap.logs import log_to_file
from kappamap.report import (
    CLASSIFICATION_RULE,
    ensemble_profiles_figure,
    html_report,
    kappa_scatter_figure,
    phase_map_figure,
    save_figure,
)

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.report")
page_dir = Path(sm.output.html).parent
gallery = [(os.path.relpath(figure, page_dir), run_title(json.loads(Path(result).read_text())))
           for figure, result in zip(sm.input.run_figures, sm.input.run_results)]
with xr.open_dataset(sm.input.phase_map) as phase_map, xr.open_dataset(sm.input.summary) as summary:
    figures = {sm.output.figure: phase_map_figure(summary),
               sm.output.ensembles: ensemble_profiles_figure(summary),
               sm.output.scatter: kappa_scatter_figure(phase_map, summary)}
    for (png, fig), pdf in zip(figures.items(), sm.output.pdfs):
        save_figure(fig, png)
        save_figure(fig, pdf)
    page = html_report(summary, phase_map, list(figures), CLASSIFICATION_RULE, gallery=gallery)
Path(sm.output.html).write_text(page)
log.info("wrote %s, %d figures (PNG and PDF) and a gallery of %d runs", sm.output.html, len(figures), len(gallery))
