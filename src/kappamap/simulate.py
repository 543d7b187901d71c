"""The simulation stage: build and relax a packing, inflate its centre sphere, relax again.

Each function runs one LAMMPS template of ``workflow/lammps`` through
:func:`kappamap.lammps.run_lammps`, then measures the relaxed state from its
full-precision dump (contacts, rattlers, pressures, health check) and returns a
JSON-ready record.  Units are LAMMPS ``units lj`` throughout.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .contacts import (
    contact_changes,
    contact_network,
    contact_number,
    expected_pressure_ratio,
    rattlers,
    virial_pressure,
    wall_pressure,
)
from .dump import Dump, read_dump
from .geometry import (
    SMALL_RADIUS,
    auto_timestep,
    contact_damping_ratio,
    drag_coefficient,
    species_counts,
    wall_radius,
)
from .lammps import Launcher, LammpsRun, run_lammps

CENTRE_ID = 1
"""Atom id of the centre sphere in every packing."""

TEMPLATES = Path(__file__).resolve().parents[2] / "workflow" / "lammps"
"""Default location of the LAMMPS input templates (the repository's workflow/lammps)."""


@dataclass(frozen=True)
class PackParams:
    """Parameters of one packing (a sweep point without its inflation).

    Attributes
    ----------
    n_atoms : int
        Spheres, the fixed centre included.
    k_n : float
        Hertz stiffness [lj force / lj length^1.5].
    phi : float
        Target packing fraction (dimensionless).
    drag_ratio : float
        Drag damping ratio zeta_drag = gamma_drag / (2 sqrt(m k_n)) (dimensionless).
    seed : int
        Seed of the random start.
    gamma_n : float
        Normal contact damping [1 / (lj time lj length^0.5)].
    phi_start : float
        Packing fraction of the random start (dimensionless).
    compress_time : float
        Duration of the wall compression [lj time].
    timestep : float or None
        Time step [lj time]; None applies :func:`kappamap.geometry.auto_timestep`.
    force_tolerance : float
        Convergence: largest force on a mobile sphere [lj force].
    ke_tolerance : float
        Convergence: kinetic energy per mobile sphere [lj energy].
    max_steps : int
        Step limit of each relaxation.
    check_every : int
        Steps between convergence checks.
    health_tolerance : float
        Largest accepted relative deviation of the pressure ratio (dimensionless).
    """

    n_atoms: int
    k_n: float
    phi: float
    drag_ratio: float
    seed: int
    gamma_n: float = 500.0
    phi_start: float = 0.25
    compress_time: float = 20.0
    timestep: float | None = None
    force_tolerance: float = 1e-7
    ke_tolerance: float = 1e-14
    max_steps: int = 2_000_000
    check_every: int = 100
    health_tolerance: float = 0.02

    @property
    def r_out(self) -> float:
        """Wall radius [lj length]."""
        return wall_radius(self.n_atoms, self.phi)

    @property
    def dt(self) -> float:
        """Time step actually used [lj time]."""
        return self.timestep if self.timestep else auto_timestep(self.k_n, self.gamma_n)

    @property
    def gamma_drag(self) -> float:
        """``fix viscous`` coefficient [lj mass / lj time]."""
        return drag_coefficient(self.drag_ratio, self.k_n)


def _common_variables(p: PackParams, out: Path, templates: Path, max_steps: int) -> dict[str, Any]:
    return {
        "r_out": p.r_out, "k_n": float(p.k_n), "gamma_n": float(p.gamma_n),
        "gamma_drag": p.gamma_drag, "dt": p.dt, "f_tol": float(p.force_tolerance),
        "ke_tol": float(p.ke_tolerance), "max_steps": int(max_steps),
        "check_every": int(p.check_every), "thermo_every": max(1000, 10 * int(p.check_every)),
        "out": str(out), "kappamap_dir": str(templates),
    }


def measure_state(dump: Dump, r_out: float, k_n: float, health_tolerance: float) -> dict[str, Any]:
    """Contacts, pressures and the health check of one relaxed state (masses checked first).

    Parameters
    ----------
    dump : Dump
        Full-precision dump with ``radius x y z f_wall[2] f_wall[3] f_wall[4]``.
    r_out : float
        Wall radius [lj length].
    k_n : float
        Hertz stiffness [lj force / lj length^1.5].
    health_tolerance : float
        Accepted relative deviation of the pressure ratio from force balance.
    """
    _check_masses(dump)
    positions = dump.positions
    radii = dump.column("radius")
    network = contact_network(positions, radii, r_out)
    fixed = dump.ids == CENTRE_ID
    is_rattler = rattlers(network, fixed=fixed)
    z_all, z = contact_number(network, is_rattler)
    wall_forces = np.column_stack([dump.column(f"f_wall[{k}]") for k in (2, 3, 4)])
    p_wall = wall_pressure(wall_forces, r_out)
    p_virial = virial_pressure(network, k_n, r_out)
    ratio = p_virial / p_wall if p_wall > 0 else float("nan")
    expected = expected_pressure_ratio(positions, wall_forces, r_out)
    deviation = ratio / expected - 1.0 if np.isfinite(expected) else float("nan")
    mean_overlap_reff = float(np.mean(network.overlap * network.reff)) if len(network.overlap) else 0.0
    return {
        "pressure_wall": p_wall,
        "pressure_virial": p_virial,
        "pressure_ratio": ratio,
        "pressure_ratio_expected": expected,
        "pressure_ratio_deviation": deviation,
        "healthy": bool(np.isfinite(deviation) and abs(deviation) <= health_tolerance),
        "contact_number": z,
        "contact_number_with_rattlers": z_all,
        "rattler_fraction": float(is_rattler.mean()),
        "n_contacts": int(len(network.pairs)),
        "n_wall_contacts": int(len(network.wall)),
        "mean_overlap": float(np.mean(network.overlap)) if len(network.overlap) else 0.0,
        "mean_overlap_reff": mean_overlap_reff,
        "all_masses_one": True,  # _check_masses raised otherwise
    }


def _stage_summary(out: Path, run: LammpsRun, stage: str, launcher: Launcher) -> dict[str, Any]:
    stats = json.loads((out / "stage.json").read_text())
    converged = stats["max_force"] < stats["f_tol"] and stats["ke_per_sphere"] < stats["ke_tol"]
    timing = run.stages[stage]
    return {
        "steps": int(stats["steps"]),
        "max_steps": int(stats["max_steps"]),
        "final_max_force": float(stats["max_force"]),
        "final_ke_per_sphere": float(stats["ke_per_sphere"]),
        "converged": bool(converged),
        "loop_seconds": timing.loop_seconds,
        "lammps_wall_seconds": run.wall_seconds,
        "lammps_loop_seconds": run.loop_seconds,
        "lammps_procs": timing.procs,
        "mpi_ranks": launcher.ranks,
        "omp_threads": launcher.omp_threads,
    }


def run_packing(p: PackParams, out: Path, log: Path, launcher: Launcher = Launcher(),
                templates: Path = TEMPLATES) -> dict[str, Any]:
    """Build, compress and relax one packing with ``pack.in``.

    Writes ``state.dump``, ``state.data`` and ``stage.json`` into ``out`` and
    the LAMMPS log to ``log``.

    Returns
    -------
    dict
        The packing record: parameters, derived quantities, the relaxation and
        the measured state (see README, "Run record").
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n_small, n_large = species_counts(p.n_atoms)
    variables = {
        "n_small": n_small, "n_large": n_large, "phi_target": float(p.phi),
        "phi_start": float(p.phi_start), "compress_time": float(p.compress_time),
        "seed": int(p.seed), **_common_variables(p, out, templates, p.max_steps),
    }
    run = run_lammps(launcher, templates / "pack.in", variables, log)
    relax = _stage_summary(out, run, "relax", launcher)
    relax["compress_steps"] = run.stages["compress"].steps
    relax["compress_loop_seconds"] = run.stages["compress"].loop_seconds
    state = measure_state(read_dump(out / "state.dump"), p.r_out, p.k_n, p.health_tolerance)
    return {
        "kappamap_version": __version__,
        "lammps_version": run.version,
        "parameters": asdict(p),
        "derived": {
            "r_out": p.r_out, "n_small": n_small, "n_large": n_large, "dt": p.dt,
            "gamma_drag": p.gamma_drag,
            "contact_damping_ratio": contact_damping_ratio(p.gamma_n, p.k_n),
            "contact_damping_ratio_typical": contact_damping_ratio(
                p.gamma_n, p.k_n, state["mean_overlap_reff"]),
            "drag_ratio": p.drag_ratio,
        },
        "pack": {**relax, **state},
    }


def run_inflation(pack_record: dict[str, Any], inflation: float, pack_dir: Path, out: Path,
                  log: Path, launcher: Launcher = Launcher(), templates: Path = TEMPLATES,
                  max_steps: int | None = None) -> dict[str, Any]:
    """Inflate the centre sphere of a relaxed packing by ``inflation`` percent and relax.

    Parameters
    ----------
    pack_record : dict
        Record returned by :func:`run_packing` for the packing in ``pack_dir``.
    inflation : float
        Growth of the centre sphere's radius [percent], in (0, 100).
    pack_dir, out, log : Path
        Packing directory (``state.data``, ``state.dump``), output directory, LAMMPS log.
    max_steps : int, optional
        Step limit of the relaxation; default that of the packing.

    Returns
    -------
    dict
        The packing record extended by ``inflation`` (relaxation, state,
        contacts broken and made) and the overall ``converged``/``healthy`` flags.
    """
    if not 0.0 < inflation < 100.0:
        raise ValueError(f"inflation must lie in (0, 100) percent, got {inflation}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = PackParams(**pack_record["parameters"])
    steps = int(max_steps if max_steps is not None else p.max_steps)
    before = read_dump(Path(pack_dir) / "state.dump")
    r_in_before = float(before.atoms.loc[CENTRE_ID, "radius"])
    r_in = r_in_before * (1.0 + inflation / 100.0)
    variables = {
        "data": str(Path(pack_dir) / "state.data"), "inflated_diameter": 2.0 * r_in,
        **_common_variables(p, out, templates, steps),
    }
    run = run_lammps(launcher, templates / "inflate.in", variables, log)
    relax = _stage_summary(out, run, "relax", launcher)
    after = read_dump(out / "state.dump")
    state = measure_state(after, p.r_out, p.k_n, p.health_tolerance)
    net_before = contact_network(before.positions, before.column("radius"), p.r_out)
    net_after = contact_network(after.positions, after.column("radius"), p.r_out)
    broken, made = contact_changes(net_before, net_after, before.ids, after.ids)
    record = dict(pack_record)
    record["lammps_version"] = run.version
    record["inflation"] = {
        "inflation_percent": float(inflation), "r_in_before": r_in_before, "r_in": r_in,
        **relax, **state,
        "contacts_broken": broken, "contacts_made": made,
        "contacts_changed": broken + made,
        "contacts_changed_fraction": (broken + made) / max(1, net_before.pairs.shape[0] + len(net_before.wall)),
    }
    record["converged"] = bool(pack_record["pack"]["converged"] and relax["converged"])
    record["healthy"] = bool(pack_record["pack"]["healthy"] and state["healthy"])
    return record


def _check_masses(dump: Dump) -> None:
    """Every mass must be exactly 1 (atom_style sphere would derive it from the diameter)."""
    masses = dump.column("mass")
    if not np.all(masses == 1.0):
        bad = dump.ids[masses != 1.0][:5]
        raise RuntimeError(f"masses differ from 1 for atoms {bad.tolist()} (range {masses.min()}..{masses.max()})")


def write_json(path: Path, record: dict[str, Any]) -> None:
    """Write a record as JSON (NaN/inf become null) atomically (:func:`kappamap.files.write_json`)."""
    from kappamap.files import write_json as _write_json

    _write_json(path, record)
