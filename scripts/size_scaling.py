"""Adapter: kappa(N), delta_bic(N) and kappa_inf of the seed ensembles (rule size_scaling)."""

from pathlib import Path

import xarray as xr

from kappamap.logs import log_to_file
from kappamap.phasemap import write_netcdf
from kappamap.sizescaling import plot_size_scaling, size_scaling

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.size_scaling")
with xr.open_dataset(sm.input.summary) as summary:
    scaling = size_scaling(summary.load(), curves=sm.params.curves)
write_netcdf(scaling, sm.output.scaling)
plot_size_scaling(scaling, str(Path(sm.output.figure).with_suffix("")))
log.info("wrote %s, %s and %s (%s curves, config size_scaling.curves)", sm.output.scaling, sm.output.figure,
         sm.output.pdf, sm.params.curves)
