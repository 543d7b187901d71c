"""Adapter: inflate the centre sphere of one packing and relax again (rule inflate)."""

import json
from pathlib import Path

from kappamap.lammps import Launcher
from kappamap.logs import log_to_file
from kappamap.simulate import run_inflation, write_json

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log.script, "kappamap.inflate")
pack_record = json.loads(Path(sm.input.record).read_text())
lammps = sm.config["lammps"]
launcher = Launcher(ranks=sm.threads, mpi=lammps["mpi"], omp_threads=lammps["omp_threads"])
log.info("inflating by %s percent on %d rank(s)", sm.params.inflation, sm.threads)
try:
    record = run_inflation(pack_record, sm.params.inflation, pack_dir=Path(sm.input.data).parent,
                           out=Path(sm.output.dump).parent, log=Path(sm.log.lammps),
                           launcher=launcher, templates=Path(sm.params.lammps_dir),
                           max_steps=sm.params.max_steps)
except Exception:
    log.exception("inflation failed")
    raise
infl = record["inflation"]
log.info("relaxation: %d steps, stop: %s, converged = %s, static max force %.3g lj force, contacts changed %d",
         infl["steps"], infl["stop_reason"], infl["converged"], infl["final_max_force"], infl["contacts_changed"])
write_json(Path(sm.output.record), record)
