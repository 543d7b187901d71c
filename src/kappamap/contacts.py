"""Contact network, contact number, rattlers and pressures of a relaxed packing.

All functions work on arrays from a full-precision dump (positions in lj
length, radii in lj length) for the Hertzian law of LAMMPS
``gran/hertz/history``: the elastic normal force of an overlap delta is
k_n delta sqrt(delta R_eff) with R_eff = R_i R_j / (R_i + R_j).  The wall is a
sphere of radius r_out centred on the origin; LAMMPS uses its (concave)
curvature, R_eff = a r_out / (r_out - a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

MIN_CONTACTS_STABLE = 4
"""A frictionless sphere in 3D needs d + 1 = 4 contacts to be mechanically stable."""


@dataclass(frozen=True)
class ContactNetwork:
    """Contacts of one configuration.

    Attributes
    ----------
    pairs : ndarray of int, shape (n_contacts, 2)
        Row indices (into the input arrays) of touching pairs, i < j.
    overlap : ndarray, shape (n_contacts,)
        Pair overlaps delta = a_i + a_j - |r_i - r_j| > 0 [lj length].
    distance : ndarray, shape (n_contacts,)
        Centre distances |r_i - r_j| [lj length].
    reff : ndarray, shape (n_contacts,)
        Effective radii a_i a_j / (a_i + a_j) [lj length].
    wall : ndarray of int, shape (n_wall,)
        Row indices of spheres touching the wall.
    wall_overlap : ndarray, shape (n_wall,)
        Wall overlaps |r_i| + a_i - r_out > 0 [lj length].
    n_atoms : int
        Number of spheres.
    """

    pairs: np.ndarray
    overlap: np.ndarray
    distance: np.ndarray
    reff: np.ndarray
    wall: np.ndarray
    wall_overlap: np.ndarray
    n_atoms: int

    def contacts_per_sphere(self) -> np.ndarray:
        """Number of contacts of each sphere, wall contacts included, shape (n_atoms,)."""
        counts = np.bincount(self.pairs.ravel(), minlength=self.n_atoms)
        counts += np.bincount(self.wall, minlength=self.n_atoms)
        return counts


def contact_network(positions: np.ndarray, radii: np.ndarray, r_out: float) -> ContactNetwork:
    """Find all sphere-sphere and sphere-wall contacts.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Sphere centres [lj length], wall centred on the origin.
    radii : ndarray, shape (n,)
        Sphere radii [lj length].
    r_out : float
        Wall radius [lj length].
    """
    positions = np.asarray(positions, dtype=float)
    radii = np.asarray(radii, dtype=float)
    tree = cKDTree(positions)
    candidates = tree.query_pairs(r=2.0 * float(radii.max()), output_type="ndarray")
    if len(candidates) == 0:
        candidates = np.empty((0, 2), dtype=np.int64)
    i, j = candidates[:, 0], candidates[:, 1]
    distance = np.linalg.norm(positions[i] - positions[j], axis=1)
    overlap = radii[i] + radii[j] - distance
    touching = overlap > 0.0
    i, j = i[touching], j[touching]
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    pairs = np.column_stack([i, j]).astype(np.int64)
    reff = radii[i] * radii[j] / (radii[i] + radii[j])
    wall_overlap_all = np.linalg.norm(positions, axis=1) + radii - r_out
    wall = np.flatnonzero(wall_overlap_all > 0.0)
    return ContactNetwork(
        pairs=pairs,
        overlap=overlap[touching][order],
        distance=distance[touching][order],
        reff=reff,
        wall=wall,
        wall_overlap=wall_overlap_all[wall],
        n_atoms=len(radii),
    )


def rattlers(network: ContactNetwork, fixed: np.ndarray | None = None) -> np.ndarray:
    """Flag rattlers: spheres left with fewer than 4 contacts after iterative removal.

    Parameters
    ----------
    network : ContactNetwork
    fixed : ndarray of bool, shape (n_atoms,), optional
        Spheres that are never rattlers (the frozen centre sphere).

    Returns
    -------
    ndarray of bool, shape (n_atoms,)
    """
    n = network.n_atoms
    is_rattler = np.zeros(n, dtype=bool)
    fixed = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
    pairs = network.pairs
    wall_counts = np.bincount(network.wall, minlength=n)
    while True:
        alive = ~is_rattler[pairs[:, 0]] & ~is_rattler[pairs[:, 1]]
        counts = np.bincount(pairs[alive].ravel(), minlength=n) + wall_counts
        new = (counts < MIN_CONTACTS_STABLE) & ~is_rattler & ~fixed
        if not new.any():
            return is_rattler
        is_rattler |= new


def contact_number(network: ContactNetwork, is_rattler: np.ndarray) -> tuple[float, float]:
    """Mean contact number Z, wall contacts included (dimensionless).

    Returns
    -------
    z_all : float
        Mean over all spheres, rattlers included.
    z_backbone : float
        Mean over non-rattlers, counting only contacts between non-rattlers
        (and with the wall).
    """
    counts_all = network.contacts_per_sphere()
    keep = ~is_rattler
    alive = keep[network.pairs[:, 0]] & keep[network.pairs[:, 1]]
    counts = np.bincount(network.pairs[alive].ravel(), minlength=network.n_atoms)
    counts += np.bincount(network.wall, minlength=network.n_atoms)
    z_backbone = float(counts[keep].mean()) if keep.any() else float("nan")
    return float(counts_all.mean()), z_backbone


def hertz_force(overlap: np.ndarray, reff: np.ndarray, k_n: float) -> np.ndarray:
    """Elastic Hertz normal force k_n delta sqrt(delta R_eff) [lj force], same shape as ``overlap``."""
    overlap = np.asarray(overlap, dtype=float)
    return k_n * overlap * np.sqrt(overlap * np.asarray(reff, dtype=float))


def wall_reff(radii: np.ndarray, r_out: float) -> np.ndarray:
    """Effective radius a r_out / (r_out - a) of a sphere on the concave wall [lj length]."""
    radii = np.asarray(radii, dtype=float)
    return radii * r_out / (r_out - radii)


def virial_pressure(network: ContactNetwork, k_n: float, r_out: float) -> float:
    """Pair-contact virial pressure sum(f_ij |r_ij|) / (3 V), V = 4/3 pi r_out^3 [lj pressure]."""
    force = hertz_force(network.overlap, network.reff, k_n)
    volume = 4.0 / 3.0 * math.pi * r_out**3
    return float(np.sum(force * network.distance) / (3.0 * volume))


def wall_pressure(wall_forces: np.ndarray, r_out: float) -> float:
    """Total wall force magnitude over the wall area 4 pi r_out^2 [lj pressure].

    Parameters
    ----------
    wall_forces : ndarray, shape (n, 3)
        Force of each sphere on the wall [lj force] (``fix wall/gran/region ... contacts``).
    """
    magnitude = np.linalg.norm(np.asarray(wall_forces, dtype=float), axis=1)
    return float(magnitude.sum() / (4.0 * math.pi * r_out**2))


def expected_pressure_ratio(positions: np.ndarray, wall_forces: np.ndarray, r_out: float) -> float:
    """Virial over wall pressure that exact force balance implies (dimensionless).

    In equilibrium sum_i r_i . F_i = 0, so the pair virial equals the virial of
    the wall forces, which act at the sphere centres, |r_i| < r_out: the ratio
    is the wall-force-weighted mean of |r_i| / r_out, about (r_out - <a>) / r_out.
    """
    magnitude = np.linalg.norm(np.asarray(wall_forces, dtype=float), axis=1)
    if magnitude.sum() <= 0.0:
        return float("nan")
    radius = np.linalg.norm(np.asarray(positions, dtype=float), axis=1)
    return float(np.sum(magnitude * radius) / (r_out * magnitude.sum()))


def contact_changes(before: ContactNetwork, after: ContactNetwork, ids_before: np.ndarray,
                    ids_after: np.ndarray) -> tuple[int, int]:
    """Numbers of contacts broken and made between two configurations.

    Sphere-sphere and sphere-wall contacts both count.  Rows are matched by
    atom id, so the two configurations may list the atoms in any order.

    Returns
    -------
    broken, made : int
    """

    def keys(network: ContactNetwork, ids: np.ndarray) -> set[tuple[int, int]]:
        a, b = ids[network.pairs[:, 0]], ids[network.pairs[:, 1]]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        found = set(zip(lo.tolist(), hi.tolist()))
        found.update((int(k), -1) for k in ids[network.wall])
        return found

    old, new = keys(before, np.asarray(ids_before)), keys(after, np.asarray(ids_after))
    return len(old - new), len(new - old)
