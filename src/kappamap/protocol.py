"""What LAMMPS is asked to do: the protocol's parameters and the inputs of each stage.

The physics of a run lives in the LAMMPS templates (``kappamap/templates``) and
in the values this module passes to them as ``-var``: the packing's parameters
(:class:`PackParams`, with the derived wall radius, time steps and drag), the
templates each protocol runs, and the inflated radius.  Its code is part of the
protocol fingerprint (:data:`kappamap.codedigest.SIMULATION_PHYSICS_ENTRY`), so a
change here moves new runs to a new ``protocol~`` directory; the running of LAMMPS,
the measurements and the records (:mod:`kappamap.simulate`) are not.  Units are
LAMMPS ``units lj``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .geometry import MASS, auto_timestep, drag_coefficient, wall_radius

__all__ = ["PROTOCOLS", "RELAX_SCRIPTS", "START_BOX_MARGIN", "FireSettings", "PackParams", "lammps_variables",
           "relax_limit", "relax_scripts", "pack_inputs", "inflated_radius", "inflation_inputs"]

PROTOCOLS = ("fire", "damped-md")
"""Relaxation protocols: FIRE 2.0 minimisation, or damped Newtonian dynamics (the paper's)."""

RELAX_SCRIPTS = {"fire": ("fire_wall.in", "relax_fire.in"), "damped-md": ("relax_damped-md.in",)}
"""Templates of each protocol's relaxation, run after pack.in or inflate.in."""


@dataclass(frozen=True)
class FireSettings:
    """Settings of LAMMPS ``min_style fire`` (FIRE 2.0), ``min_modify`` keywords.

    Attributes
    ----------
    timestep_factor : float
        Initial FIRE time step over sqrt(m / k_n) (dimensionless): FIRE's path is then the
        same at every k_n, since the static equilibrium does not depend on k_n.
    tmax : float
        Largest time step over the initial one (dimensionless); LAMMPS's default 10 stalls here.
    dmax : float
        Largest displacement of a sphere in one iteration [lj length].
    delaystep : int
        Iterations after a restart before the time step may grow.
    vdfmax : int
        Consecutive iterations with P(t) < 0 after which LAMMPS stops (not converged).
    integrator : str
        ``eulerimplicit``, ``verlet``, ``leapfrog`` or ``eulerexplicit``.
    max_iterations : int
        Iteration limit of each FIRE relaxation; reaching it gives converged = false.
    """

    timestep_factor: float = 0.2236
    tmax: float = 4.0
    dmax: float = 0.1
    delaystep: int = 20
    vdfmax: int = 1_000_000
    integrator: str = "eulerimplicit"
    max_iterations: int = 2_000_000


@dataclass(frozen=True)
class PackParams:
    """Parameters of one packing (a sweep point without its inflation).

    Attributes
    ----------
    n_atoms : int
        Spheres, the fixed centre included.
    k_n : float
        Hertz stiffness [lj pressure].
    phi : float
        Target packing fraction (dimensionless).
    drag_ratio : float
        Drag damping ratio zeta_drag = gamma_drag / (2 sqrt(m k_n)) (dimensionless).
    seed : int
        Seed of the random start.
    gamma_n : float
        Normal contact damping [1 / (lj time lj length)].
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
    protocol : str
        Relaxation protocol, one of ``PROTOCOLS``.
    fire : FireSettings
        Settings of the FIRE protocol (a mapping is converted).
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
    protocol: str = "fire"
    fire: FireSettings = field(default_factory=FireSettings)

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if isinstance(self.fire, Mapping):
            object.__setattr__(self, "fire", FireSettings(**self.fire))

    @classmethod
    def from_config(cls, point: Mapping[str, Any], simulation: Mapping[str, Any]) -> PackParams:
        """Parameters of one packing from a sweep point and the config's ``simulation`` section.

        Parameters
        ----------
        point : mapping
            ``n_atoms``, ``k_n``, ``phi``, ``drag_ratio``, ``seed`` (a row of the sweep table).
        simulation : mapping
            The validated ``simulation:`` section (schema defaults filled in).
        """
        fire_keys = {f.name for f in fields(FireSettings)}
        return cls(
            n_atoms=int(point["n_atoms"]), k_n=float(point["k_n"]), phi=float(point["phi"]),
            drag_ratio=float(point["drag_ratio"]), seed=int(point["seed"]),
            gamma_n=float(simulation["gamma_n"]), phi_start=float(simulation["phi_start"]),
            compress_time=float(simulation["compress_time"]), timestep=simulation["timestep"],
            force_tolerance=float(simulation["force_tolerance"]),
            ke_tolerance=float(simulation["ke_tolerance"]),
            max_steps=int(simulation["max_steps_pack"]), check_every=int(simulation["check_every"]),
            health_tolerance=float(simulation["health_tolerance"]),
            protocol=str(simulation["protocol"]),
            fire=FireSettings(**{k: v for k, v in (simulation.get("fire") or {}).items() if k in fire_keys}),
        )

    @property
    def r_start(self) -> float:
        """Wall radius of the random start at ``phi_start`` [lj length]."""
        return self.r_out * (self.phi / self.phi_start) ** (1.0 / 3.0)

    @property
    def r_out(self) -> float:
        """Wall radius [lj length]."""
        return wall_radius(self.n_atoms, self.phi)

    @property
    def dt(self) -> float:
        """Time step actually used [lj time]."""
        return self.timestep if self.timestep else auto_timestep(self.k_n, self.gamma_n)

    @property
    def fire_dt(self) -> float:
        """Initial FIRE time step [lj time]: ``fire.timestep_factor * sqrt(m / k_n)``."""
        return float(self.fire.timestep_factor) * math.sqrt(MASS / self.k_n)

    @property
    def gamma_drag(self) -> float:
        """``fix viscous`` coefficient [lj mass / lj time]."""
        return drag_coefficient(self.drag_ratio, self.k_n)


def lammps_variables(p: PackParams, out: Path, templates: Path, max_steps: int) -> dict[str, Any]:
    """The ``-var`` values both stages pass to the templates: the contact law, drag, time steps,
    convergence and output settings, the FIRE settings, and the step limit ``max_steps``."""
    variables: dict[str, Any] = {
        "r_out": p.r_out, "k_n": float(p.k_n), "gamma_n": float(p.gamma_n),
        "gamma_drag": p.gamma_drag, "dt": p.dt, "f_tol": float(p.force_tolerance),
        "ke_tol": float(p.ke_tolerance), "max_steps": int(max_steps),
        "check_every": int(p.check_every), "thermo_every": max(1000, 10 * int(p.check_every)),
        "out": str(out), "kappamap_dir": str(templates),
    }
    if p.protocol == "fire":
        variables.update({
            "fire_dt": p.fire_dt, "fire_tmax": float(p.fire.tmax), "fire_dmax": float(p.fire.dmax),
            "fire_delaystep": int(p.fire.delaystep), "fire_vdfmax": int(p.fire.vdfmax),
            "fire_integrator": p.fire.integrator, "max_evals": 10 * int(max_steps),
        })
    return variables


def relax_limit(p: PackParams, md_steps: int) -> int:
    """Step (MD) or iteration (FIRE) limit of one relaxation."""
    return int(p.fire.max_iterations) if p.protocol == "fire" else int(md_steps)


def relax_scripts(templates: Path, first: str, p: PackParams, last: tuple[str, ...]) -> list[Path]:
    """The templates of one stage: ``first``, the protocol's relaxation, the report, then ``last``."""
    return [templates / name for name in (first, *RELAX_SCRIPTS[p.protocol], "report.in", *last)]


START_BOX_MARGIN = 2.0
"""Half-width of the random start's simulation box beyond its wall radius [lj length]."""


def pack_inputs(p: PackParams, out: Path, templates: Path, start_data: Path) -> tuple[list[Path], dict[str, Any]]:
    """Templates and ``-var`` values of a packing: compress the random start ``start_data``, relax, save.

    Returns
    -------
    (list of Path, dict)
        The templates in order and their variables.
    """
    variables = {
        "data": str(start_data), "r_start": p.r_start, "compress_time": float(p.compress_time),
        **lammps_variables(p, out, templates, relax_limit(p, p.max_steps)),
    }
    return relax_scripts(templates, "pack.in", p, ("save.in",)), variables


def inflated_radius(r_before: float, inflation: float) -> float:
    """Radius of the centre sphere after an inflation of ``inflation`` percent [lj length]."""
    return r_before * (1.0 + inflation / 100.0)


def inflation_inputs(p: PackParams, out: Path, templates: Path, pack_data: Path, r_in: float, steps: int,
                     resume: tuple[Path, int] | None = None) -> tuple[list[Path], dict[str, Any]]:
    """Templates and ``-var`` values of an inflation of the packing ``pack_data`` to radius ``r_in``.

    Parameters
    ----------
    steps : int
        Step (damped MD) or iteration (FIRE) limit of the relaxation (:func:`relax_limit`).
    resume : (Path, int), optional
        A dump of an earlier relaxation of this inflation and its timestep: the relaxation
        starts from its positions and velocities (``resume.in``).
    """
    variables = {"data": str(pack_data), "inflated_diameter": 2.0 * r_in,
                 **lammps_variables(p, out, templates, steps)}
    scripts = relax_scripts(templates, "inflate.in", p, ())
    if resume is not None:
        variables.update(resume_dump=str(resume[0]), resume_step=int(resume[1]))
        scripts.insert(1, templates / "resume.in")
    return scripts, variables
