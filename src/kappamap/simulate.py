"""The simulation stage: build and relax a packing, inflate its centre sphere, relax again.

Each function runs LAMMPS templates of ``kappamap/templates`` (package data), with the
values :mod:`kappamap.protocol` gives them, through :func:`kappamap.lammps.run_lammps`, with the relaxation of the chosen
protocol (``"fire"`` or ``"damped-md"``), then measures the relaxed state from
its full-precision dump (contacts, rattlers, pressures, health check) and
returns a JSON-ready record.  Units are LAMMPS ``units lj`` throughout; with
the Hertz law k_n is in lj pressure, so P / k_n is dimensionless.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .codedigest import simulation_physics_digest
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
from .geometry import SMALL_RADIUS, contact_damping_ratio, species_counts
from .lammps import Launcher, LammpsRun, run_lammps
from .placement import random_placement, write_start_data
from .protocol import (  # noqa: F401  (PROTOCOLS, RELAX_SCRIPTS, FireSettings: re-exported)
    PROTOCOLS,
    RELAX_SCRIPTS,
    START_BOX_MARGIN,
    FireSettings,
    PackParams,
    inflated_radius,
    inflation_inputs,
    pack_inputs,
    relax_limit,
)
from .sweep import TEMPLATES, templates_digest

CENTRE_ID = 1
"""Atom id of the centre sphere in every packing."""

ISOSTATIC_CONTACT_NUMBER = 6
"""Z of an isostatic packing of frictionless spheres in 3D (2 d)."""

CONVERGED_STOP = "force tolerance"
"""LAMMPS's stopping criterion of a minimisation that reached ``force_tolerance``."""
LIMIT_STOPS = frozenset({"step limit", "max iterations", "max force evaluations"})
"""Stop reasons of a relaxation that reached its step or iteration limit (damped MD; LAMMPS's words
for FIRE): with a larger limit it would have gone on."""

JAMMING_PRESSURE_FACTOR = 100.0
"""A packing is jammed when its wall pressure exceeds this many times the pressure that
forces at ``force_tolerance`` could hold up (:func:`jamming_check`)."""


def jamming_check(pressure_wall: float, contact_number: float, force_tolerance: float) -> bool:
    """Whether a relaxed packing is jammed: a backbone under a stress its residual forces cannot explain.

    Below phi_J a relaxation ends with the spheres barely touching: every wall force is
    below ``force_tolerance``, so the wall pressure is at most about
    ``force_tolerance / (2 r_small)^2``.  A jammed packing pushes on the wall with its
    elastic backbone, at a pressure many decades above that (docs/simulation.md gives the
    measured values on both sides).  Z - 6 is no test: with the wall, Z without rattlers
    tends to 6 - (wall contacts / backbone spheres) < 6 at jamming.

    Parameters
    ----------
    pressure_wall : float
        Wall pressure of the relaxed packing [lj pressure].
    contact_number : float
        Mean contact number without rattlers (NaN when every sphere is a rattler).
    force_tolerance : float
        Convergence tolerance of the largest static force [lj force].

    Returns
    -------
    bool
    """
    residual_pressure = force_tolerance / (2.0 * SMALL_RADIUS) ** 2
    return bool(np.isfinite(contact_number) and np.isfinite(pressure_wall)
                and pressure_wall > JAMMING_PRESSURE_FACTOR * residual_pressure)


def measure_state(dump: Dump, r_out: float, k_n: float, health_tolerance: float) -> dict[str, Any]:
    """Contacts, pressures and the health check of one relaxed state (masses checked first).

    Parameters
    ----------
    dump : Dump
        Full-precision dump with ``radius x y z f_wall[2] f_wall[3] f_wall[4]``.
    r_out : float
        Wall radius [lj length].
    k_n : float
        Hertz stiffness [lj pressure].
    health_tolerance : float
        Accepted relative deviation of the pressure ratio from force balance.

    Returns
    -------
    dict
        Among others ``pressure_over_k_n``, the wall pressure over k_n (dimensionless:
        Hertz k_n is a pressure), and ``excess_contact_number`` Z - 6 (Z without
        rattlers; 2d = 6 is the isostatic value of frictionless spheres).
    """
    if len(dump.ids) and int(dump.ids.max()) != len(dump.ids):
        raise RuntimeError(f"the dump holds {len(dump.ids)} atoms with ids up to {int(dump.ids.max())}")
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
        "pressure_over_k_n": p_wall / k_n,
        "pressure_virial": p_virial,
        "pressure_ratio": ratio,
        "pressure_ratio_expected": expected,
        "pressure_ratio_deviation": deviation,
        "healthy": bool(np.isfinite(deviation) and abs(deviation) <= health_tolerance),
        "contact_number": z,
        "excess_contact_number": z - ISOSTATIC_CONTACT_NUMBER,
        "contact_number_with_rattlers": z_all,
        "rattler_fraction": float(is_rattler.mean()),
        "n_contacts": int(len(network.pairs)),
        "n_wall_contacts": int(len(network.wall)),
        "mean_overlap": float(np.mean(network.overlap)) if len(network.overlap) else 0.0,
        "mean_overlap_reff": mean_overlap_reff,
        "all_masses_one": True,  # _check_masses raised otherwise
    }


def _stage_summary(out: Path, run: LammpsRun, stage: str, launcher: Launcher,
                   protocol: str, n_atoms: int) -> dict[str, Any]:
    """The relaxation's record from ``stage.json`` and the log.

    Converged means, for both protocols, that the largest *static* (elastic) force on
    a mobile sphere, recomputed with the velocities zeroed, is below ``f_tol``; damped
    MD also needs the kinetic energy at its last halt below ``ke_tol``, FIRE needs
    LAMMPS to have stopped on the force tolerance (not on its iteration limit or vdfmax).
    """
    stats = json.loads((out / "stage.json").read_text())
    if int(stats["n_atoms"]) != n_atoms:
        raise RuntimeError(f"LAMMPS holds {stats['n_atoms']} atoms, expected {n_atoms}")
    timing = run.stages[stage]
    static_ok = stats["max_force"] < stats["f_tol"]
    if protocol == "fire":
        stop_reason = timing.stop_reason or "unknown"
        converged = static_ok and stop_reason == CONVERGED_STOP
    else:
        converged = static_ok and stats["ke_per_sphere"] < stats["ke_tol"]
        stop_reason = "static force tolerance" if converged else (
            "step limit" if int(stats["steps"]) >= int(stats["max_steps"]) else "unknown")
    return {
        "protocol": protocol,
        "steps": int(stats["steps"]),
        "max_steps": int(stats["max_steps"]),
        "stop_reason": stop_reason,
        "final_max_force": float(stats["max_force"]),
        "final_ke_per_sphere": float(stats["ke_per_sphere"]),
        "converged": bool(converged),
        "loop_seconds": timing.loop_seconds,
        "segments": timing.segments,
        "lammps_wall_seconds": run.wall_seconds,
        "lammps_loop_seconds": run.loop_seconds,
        "lammps_procs": timing.procs,
        "mpi_ranks": launcher.ranks,
        "omp_threads": launcher.omp_threads,
    }


def stopped_at_limit(stage: Mapping[str, Any]) -> bool:
    """Whether a relaxation record (the ``pack`` or ``inflation`` stage) ended at its step limit."""
    return not stage.get("converged") and stage.get("stop_reason") in LIMIT_STOPS


def limits_kept(params: PackParams, record: Mapping[str, Any] | None) -> PackParams:
    """``params`` with the step limits of an existing packing ``record`` that did not stop at its limit.

    A packing that converged (or stopped for another reason) is the same under any
    larger limit, so the workflow asks for the limits it ran under and Snakemake's
    params trigger leaves it alone; a packing that stopped at its limit gets the
    limits of ``params`` (from the config) and runs again when they changed.  Without
    a readable record, ``params`` as they are.
    """
    try:
        stage, ran = record["pack"], record["parameters"]
        if stopped_at_limit(stage):
            return params
        fire = replace(params.fire, max_iterations=int(ran["fire"]["max_iterations"]))
        return replace(params, max_steps=int(ran["max_steps"]), fire=fire)
    except (TypeError, KeyError, ValueError):
        return params


def inflation_limit_kept(limit: int, record: Mapping[str, Any] | None) -> int:
    """The step (damped MD) or iteration (FIRE) limit to ask of an inflation: ``limit``, or that of
    an existing run ``record`` that did not stop at its limit (see :func:`limits_kept`)."""
    try:
        stage = record["inflation"]
        return int(limit) if stopped_at_limit(stage) else int(stage["max_steps"])
    except (TypeError, KeyError, ValueError):
        return int(limit)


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
    start = time.perf_counter()
    positions, radii = random_placement(p.n_atoms, p.r_start, p.seed)
    write_start_data(out / "start.data", positions, radii, half_box=p.r_start + START_BOX_MARGIN)
    placement_seconds = time.perf_counter() - start
    scripts, variables = pack_inputs(p, out, templates, out / "start.data")
    run = run_lammps(launcher, scripts, variables, log, expect_atoms=p.n_atoms, r_out=p.r_out, k_n=p.k_n)
    relax = _stage_summary(out, run, "relax", launcher, p.protocol, p.n_atoms)
    relax["placement_seconds"] = placement_seconds
    relax["templates_digest"] = templates_digest(templates)  # the LAMMPS inputs that made it
    relax["physics_code_digest"] = simulation_physics_digest()  # and the Python code of its physics
    relax["compress_steps"] = run.stages["compress"].steps
    relax["compress_loop_seconds"] = run.stages["compress"].loop_seconds
    state = measure_state(read_dump(out / "state.dump"), p.r_out, p.k_n, p.health_tolerance)
    state["jammed"] = jamming_check(state["pressure_wall"], state["contact_number"], p.force_tolerance)
    return {
        "kappamap_version": __version__,
        "lammps_version": run.version,
        "protocol": p.protocol,
        "parameters": asdict(p),
        "derived": {
            "r_out": p.r_out, "n_small": n_small, "n_large": n_large, "dt": p.dt, "fire_dt": p.fire_dt if p.protocol == "fire" else None,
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
                  max_steps: int | None = None, max_iterations: int | None = None,
                  resume_from: Path | None = None) -> dict[str, Any]:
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
        Step limit of a damped-MD relaxation; default that of the packing.
    max_iterations : int, optional
        Iteration limit of a FIRE relaxation; default ``fire.max_iterations`` of the
        packing's parameters.
    resume_from : Path, optional
        ``state.dump`` of an earlier relaxation of this same inflation that reached
        its step limit: the relaxation starts from its positions and velocities
        (``resume.in``) instead of the freshly inflated packing, for up to
        ``max_steps`` more steps.  The record's ``steps`` count this relaxation
        only; ``resumed_after_steps`` holds the dump's timestep.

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
    if p.protocol == "fire" and max_iterations is not None:
        p = replace(p, fire=replace(p.fire, max_iterations=int(max_iterations)))
    steps = relax_limit(p, int(max_steps if max_steps is not None else p.max_steps))
    before = read_dump(Path(pack_dir) / "state.dump")
    r_in_before = float(before.atoms.loc[CENTRE_ID, "radius"])
    r_in = inflated_radius(r_in_before, inflation)
    resumed_after = None if resume_from is None else _check_resume_state(Path(resume_from), before, r_in)
    scripts, variables = inflation_inputs(p, out, templates, Path(pack_dir) / "state.data", r_in, steps,
                                          resume=None if resume_from is None else (Path(resume_from), resumed_after))
    run = run_lammps(launcher, scripts, variables, log, expect_atoms=p.n_atoms, r_out=p.r_out, k_n=p.k_n)
    relax = _stage_summary(out, run, "relax", launcher, p.protocol, p.n_atoms)
    relax["templates_digest"] = templates_digest(templates)
    relax["physics_code_digest"] = simulation_physics_digest()
    if resumed_after is not None:
        relax["resumed_after_steps"] = resumed_after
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


def _check_resume_state(path: Path, before: Dump, r_in: float) -> int:
    """The timestep of a state to resume from, after checking it is this packing at this inflation."""
    state = read_dump(path)
    if not np.array_equal(np.sort(state.ids), np.sort(before.ids)):
        raise ValueError(f"{path}: its atoms are not those of the packing ({len(state.ids)} against {len(before.ids)})")
    radius = float(state.atoms.loc[CENTRE_ID, "radius"])
    if not np.isclose(radius, r_in, rtol=1e-12, atol=0.0):
        raise ValueError(f"{path}: the centre sphere has radius {radius!r} lj length, this inflation gives {r_in!r}")
    return int(state.timestep)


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
