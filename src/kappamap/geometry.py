"""Geometry and time scales of the confined bidisperse packing (LAMMPS ``units lj``).

Half of the spheres have radius 0.5 and half 0.7 (the centre sphere is one of
the small ones); every mass is 1.  The wall radius follows from N and the
packing fraction: phi = sum(4/3 pi a_i^3) / (4/3 pi r_out^3).
"""

from __future__ import annotations

import math

SMALL_RADIUS = 0.5
"""Radius of the small spheres [lj length]."""
LARGE_RADIUS = 0.7
"""Radius of the large spheres [lj length]."""
MASS = 1.0
"""Mass of every sphere [lj mass]."""
PAIR_REDUCED_MASS = MASS / 2.0
"""m_eff of a pair contact, m_i m_j / (m_i + m_j) [lj mass]."""

# Time-step rule, dt = min(DT_STIFFNESS * sqrt(m / k_n), DT_DAMPING * m / gamma_n).
# The first term resolves the contact oscillation, the second keeps the explicit
# dashpot stable when many damped contacts act on one sphere.  Calibrated on
# ../shared/calibration/lammps-relaxation.md: dt = 0.002 is stable at k_n = 2e5
# (0.85 sqrt(1/2e5) = 0.0019), and at k_n = 2000, phi = 0.70 dt = 0.01 was silently
# unstable while 0.005 (= 2.5 / 500) was fine.
DT_STIFFNESS = 0.85
DT_DAMPING = 2.5


def species_counts(n_atoms: int) -> tuple[int, int]:
    """Numbers of small and large spheres for a packing of ``n_atoms`` spheres.

    Parameters
    ----------
    n_atoms : int
        Total number of spheres, the fixed centre sphere included (>= 3).

    Returns
    -------
    n_small, n_large : int
        ``n_large = n_atoms // 2``; the small ones (the centre among them) make up the rest.
    """
    if n_atoms < 3:
        raise ValueError(f"n_atoms must be at least 3, got {n_atoms}")
    n_large = n_atoms // 2
    return n_atoms - n_large, n_large


def sphere_volume_sum(n_atoms: int) -> float:
    """Sum of the sphere volumes of the packing [lj length^3]."""
    n_small, n_large = species_counts(n_atoms)
    return 4.0 / 3.0 * math.pi * (n_small * SMALL_RADIUS**3 + n_large * LARGE_RADIUS**3)


def wall_radius(n_atoms: int, phi: float) -> float:
    """Wall radius r_out [lj length] that gives packing fraction ``phi`` (dimensionless)."""
    if not 0.0 < phi < 1.0:
        raise ValueError(f"phi must lie in (0, 1), got {phi}")
    return (sphere_volume_sum(n_atoms) / (4.0 / 3.0 * math.pi * phi)) ** (1.0 / 3.0)


def auto_timestep(k_n: float, gamma_n: float, mass: float = MASS) -> float:
    """Time step [lj time] from the documented rule (see module constants).

    Parameters
    ----------
    k_n : float
        Hertz contact stiffness [lj pressure].
    gamma_n : float
        Normal contact damping of ``gran/hertz/history`` [1 / (lj time lj length)].
    mass : float
        Sphere mass [lj mass].
    """
    dt = DT_STIFFNESS * math.sqrt(mass / k_n)
    if gamma_n > 0:
        dt = min(dt, DT_DAMPING * mass / gamma_n)
    return dt


def drag_coefficient(drag_ratio: float, k_n: float, mass: float = MASS) -> float:
    """``fix viscous`` coefficient gamma_drag [lj mass / lj time] for a drag damping ratio.

    The drag damping ratio is zeta_drag = gamma_drag / (2 sqrt(m k_n)), the damping
    ratio that the drag gives a sphere of mass m on a spring of stiffness k_n.
    """
    return 2.0 * drag_ratio * math.sqrt(mass * k_n)


def contact_damping_ratio(gamma_n: float, k_n: float, overlap_reff: float = 1.0) -> float:
    """Damping ratio of one Hertzian contact of ``gran/hertz/history`` (dimensionless).

    LAMMPS multiplies both the spring k_n and the dashpot m_eff gamma_n by
    sqrt(delta R_eff), so zeta_n = gamma_n sqrt(m_eff / k_n) / 2 * (delta R_eff)^(1/4).

    Parameters
    ----------
    gamma_n : float
        Normal damping [1 / (lj time lj length)].
    k_n : float
        Hertz stiffness [lj pressure].
    overlap_reff : float
        delta * R_eff of the contact [lj length^2]; 1 gives the reference ratio.
    """
    return 0.5 * gamma_n * math.sqrt(PAIR_REDUCED_MASS / k_n) * overlap_reff**0.25
