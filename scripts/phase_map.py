"""Adapter: combine every run's result into the phase map and the seed ensembles (rule phase_map)."""

from pathlib import Path

from kappamap.logs import log_to_file
from kappamap.phasemap import (build_phase_map, build_summary, cyclic_gc_paused, fit_options, read_records,
                               require_current_analyses, write_netcdf)

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.phase_map")
with cyclic_gc_paused():  # the records make no cycles; rescanning them cost 0.6 s per 10^4 runs
    records = read_records(sm.input.results)
    require_current_analyses(records)  # one analysis code in a map, also without Snakemake's metadata
    log.info("combining %d run records, joint fits in %d processes", len(records), sm.threads)
    write_netcdf(build_phase_map(records, config=sm.config), sm.output.phase_map)
    summary = build_summary(records, fit_options=fit_options(sm.params.analysis), workers=sm.threads)
    write_netcdf(summary, sm.output.summary)
log.info("wrote %s and %s", sm.output.phase_map, sm.output.summary)
# a complete map supersedes the partial one of an earlier failed sweep
for stale in ("phase_map.partial.nc", "phase_map_summary.partial.nc"):
    (Path(sm.output.phase_map).parent / stale).unlink(missing_ok=True)
