"""Adapter: profile, fits and figure of one run (rule analyse)."""

import json
from pathlib import Path

from kappamap.analysis import analyse_run
from kappamap.logs import log_to_file
from kappamap.files import write_json

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log[0], "kappamap.analyse")
record = json.loads(Path(sm.input.record).read_text())
try:
    result = analyse_run(record, sm.input.before, sm.input.after, sm.output.profile,
                         sm.output.figure, **sm.params.analysis)
except Exception:
    log.exception("analysis failed")
    raise
fit = result["fit"]
log.info("response %s: kappa = %s +- %s 1/lj length, delta_bic = %s", fit["response"], fit["kappa"],
         fit["kappa_err"], fit["delta_bic"])
write_json(Path(sm.output.result), result)
