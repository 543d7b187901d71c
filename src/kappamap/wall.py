"""The Hertz sphere wall as a force law in numpy, for ``fix external`` under FIRE.

LAMMPS does not apply ``fix wall/gran/region`` during ``minimize``; the FIRE
protocol therefore adds the same elastic wall force through a ``fix external``
callback (see :mod:`kappamap.driver`).  The law is that of ``fix
wall/gran/region ... hertz/history`` for the inside of a sphere of radius
r_out, without its dashpot: a sphere of radius a at distance r from the centre
overlaps the wall by delta = r + a - r_out and is pushed towards the centre by
k_n delta sqrt(delta R_eff), R_eff = a r_out / (r_out - a) (concave wall).
"""

from __future__ import annotations

import numpy as np


def hertz_wall_forces(positions: np.ndarray, radii: np.ndarray, r_out: float, k_n: float,
                      out: np.ndarray | None = None) -> np.ndarray:
    """Elastic Hertz force of the spherical wall on each sphere.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Sphere centres [lj length], wall centred on the origin.
    radii : ndarray, shape (n,)
        Sphere radii [lj length].
    r_out : float
        Wall radius [lj length].
    k_n : float
        Hertz stiffness [lj pressure].
    out : ndarray, shape (n, 3), optional
        Array to write into (for example LAMMPS's ``fix external`` force array).

    Returns
    -------
    ndarray, shape (n, 3)
        Force on each sphere [lj force]; zero for spheres not touching the wall.
    """
    positions = np.asarray(positions, dtype=float)
    radii = np.asarray(radii, dtype=float)
    forces = np.zeros_like(positions) if out is None else out
    forces[:] = 0.0
    r = np.sqrt(np.einsum("ij,ij->i", positions, positions))
    overlap = r + radii - r_out
    touching = np.flatnonzero(overlap > 0.0)
    if touching.size:
        a, delta = radii[touching], overlap[touching]
        reff = a * r_out / (r_out - a)
        magnitude = k_n * delta * np.sqrt(delta * reff)
        # r > r_out - a > 0 for a touching sphere: no division by zero
        forces[touching] = -(magnitude / r[touching])[:, None] * positions[touching]
    return forces
