"""Adapter: build and relax one packing (rule pack)."""

from pathlib import Path

from kappamap.lammps import Launcher
from kappamap.logs import log_to_file
from kappamap.simulate import PackParams, run_packing, write_json

sm = snakemake  # noqa: F821  (injected by Snakemake)
log = log_to_file(sm.log.script, "kappamap.pack")
params = PackParams(**sm.params.pack)
lammps = sm.config["lammps"]
launcher = Launcher(ranks=sm.threads, mpi=lammps["mpi"], omp_threads=lammps["omp_threads"])
log.info("packing %s (protocol %s) on %d rank(s): r_out = %r lj length, dt = %r lj time", params, params.protocol, sm.threads,
         params.r_out, params.dt)
try:
    record = run_packing(params, out=Path(sm.output.dump).parent, log=Path(sm.log.lammps),
                         launcher=launcher, templates=Path(sm.params.lammps_dir))
except Exception:
    log.exception("packing failed")
    raise
pack = record["pack"]
log.info("relaxation: %d steps, stop: %s, converged = %s, static max force %.3g lj force, healthy = %s",
         pack["steps"], pack["stop_reason"], pack["converged"], pack["final_max_force"], pack["healthy"])
write_json(Path(sm.output.record), record)
