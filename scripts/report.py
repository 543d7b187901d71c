"""Adapter: phase-map figures and the HTML report (rule report)."""

from pathlib import Path

import xarray as xr

from kappamap.logs import log_to_file
from kappamap.report import (
    CLASSIFICATION_RULE,
    ensemble_profiles_figure,
    html_report,
    phase_map_figure,
    save_figure,
)

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.report")
with xr.open_dataset(sm.input.phase_map) as phase_map, xr.open_dataset(sm.input.summary) as summary:
    save_figure(phase_map_figure(summary), sm.output.figure)
    save_figure(ensemble_profiles_figure(summary), sm.output.ensembles)
    page = html_report(summary, phase_map, [sm.output.figure, sm.output.ensembles], CLASSIFICATION_RULE)
Path(sm.output.html).write_text(page)
log.info("wrote %s", sm.output.html)
