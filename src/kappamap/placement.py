"""Random initial placement of the bidisperse spheres, in O(N) time.

Random sequential addition with a cell list: each candidate is tested only
against the spheres in its own and the 26 neighbouring cells, so the cost per
sphere does not grow with N (``create_atoms random ... overlap`` of LAMMPS tests
every candidate against all atoms placed so far).  The result is written as a
LAMMPS data file (``atom_style sphere``) that ``setup.in`` reads.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .geometry import LARGE_RADIUS, MASS, SMALL_RADIUS, species_counts

FILL_MARGIN = 0.75
"""Placed centres lie within r_start - FILL_MARGIN of the origin [lj length] (a large radius plus 0.05)."""
MAX_TRIES_PER_SPHERE = 1000


def random_placement(n_atoms: int, r_start: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping random positions of ``n_atoms`` spheres inside a sphere.

    Sphere 0 (atom id 1) is a small sphere at the origin.  The large spheres
    are placed first, then the small ones, each uniformly in the ball of radius
    ``r_start - FILL_MARGIN`` and rejected if it overlaps a sphere already placed
    (centre distance below the sum of the radii).

    Parameters
    ----------
    n_atoms : int
        Number of spheres, centre included (species from :func:`kappamap.geometry.species_counts`).
    r_start : float
        Wall radius of the start [lj length].
    seed : int
        Seed of numpy's random generator.

    Returns
    -------
    positions : ndarray, shape (n_atoms, 3)
        Centres [lj length]; row k is atom id k + 1.
    radii : ndarray, shape (n_atoms,)
        Radii [lj length]: 0.5 for the centre, then n_large times 0.7, then 0.5.

    Raises
    ------
    RuntimeError
        If a sphere cannot be placed in ``MAX_TRIES_PER_SPHERE`` tries (start too dense).
    """
    n_small, n_large = species_counts(n_atoms)
    radii = np.concatenate([[SMALL_RADIUS], np.full(n_large, LARGE_RADIUS),
                            np.full(n_small - 1, SMALL_RADIUS)])
    r_fill = r_start - FILL_MARGIN
    if r_fill <= 0:
        raise ValueError(f"r_start = {r_start} lj length leaves no room to place spheres")
    rng = np.random.default_rng(seed)
    cell = 2.0 * LARGE_RADIUS
    offset = r_fill + cell  # shifts coordinates to positive cell indices
    cells: dict[tuple[int, int, int], list[int]] = {}
    positions = np.zeros((n_atoms, 3))
    xs: list[float] = [0.0]
    ys: list[float] = [0.0]
    zs: list[float] = [0.0]
    rs: list[float] = [SMALL_RADIUS]
    cells[_cell_of(0.0, 0.0, 0.0, offset, cell)] = [0]
    neighbours = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
    batch = np.empty((0, 3))
    used = 0
    for k in range(1, n_atoms):
        a = float(radii[k])
        for _ in range(MAX_TRIES_PER_SPHERE):
            if used == len(batch):
                batch = _uniform_ball(rng, 4096, r_fill)
                used = 0
            x, y, z = batch[used]
            used += 1
            ci, cj, ck = _cell_of(x, y, z, offset, cell)
            free = True
            for dx, dy, dz in neighbours:
                for m in cells.get((ci + dx, cj + dy, ck + dz), ()):
                    s = a + rs[m]
                    ddx, ddy, ddz = x - xs[m], y - ys[m], z - zs[m]
                    if ddx * ddx + ddy * ddy + ddz * ddz < s * s:
                        free = False
                        break
                if not free:
                    break
            if free:
                xs.append(float(x)); ys.append(float(y)); zs.append(float(z)); rs.append(a)
                cells.setdefault((ci, cj, ck), []).append(k)
                break
        else:
            raise RuntimeError(f"could not place sphere {k + 1} of {n_atoms} in {MAX_TRIES_PER_SPHERE} tries "
                               f"(r_start = {r_start} lj length is too small)")
    positions[:, 0], positions[:, 1], positions[:, 2] = xs, ys, zs
    return positions, radii


def _cell_of(x: float, y: float, z: float, offset: float, cell: float) -> tuple[int, int, int]:
    return int((x + offset) // cell), int((y + offset) // cell), int((z + offset) // cell)


def _uniform_ball(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """``n`` points uniform in a ball of ``radius`` (shape (n, 3))."""
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    return direction * (radius * rng.random(n) ** (1.0 / 3.0))[:, None]


def write_start_data(path: Path, positions: np.ndarray, radii: np.ndarray, half_box: float) -> None:
    """Write a LAMMPS ``atom_style sphere`` data file: type 1 small, type 2 large, mass 1.

    Parameters
    ----------
    path : Path
    positions : ndarray, shape (n, 3)
        Centres [lj length]; row k is atom id k + 1.
    radii : ndarray, shape (n,)
        Radii [lj length], each SMALL_RADIUS or LARGE_RADIUS.
    half_box : float
        Half edge of the cubic box [lj length].
    """
    types = np.where(radii == LARGE_RADIUS, 2, 1)
    density = MASS / (4.0 / 3.0 * math.pi * radii**3)
    lines = ["kappamap random start (kappamap.placement)", "", f"{len(radii)} atoms", "2 atom types", "",
             f"{-half_box!r} {half_box!r} xlo xhi", f"{-half_box!r} {half_box!r} ylo yhi",
             f"{-half_box!r} {half_box!r} zlo zhi", "", "Atoms # sphere", ""]
    body = [f"{k + 1} {t} {2.0 * r!r} {d!r} {x!r} {y!r} {z!r}"
            for k, (t, r, d, (x, y, z)) in enumerate(zip(types.tolist(), radii.tolist(), density.tolist(),
                                                         positions.tolist()))]
    Path(path).write_text("\n".join(lines + body) + "\n")
