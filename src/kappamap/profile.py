"""Radial displacement profile of an inflation run.

The displacement of every particle is ``x_after - x_before`` (atoms matched by
id, in any order).  Its radial component is taken along the unit vector from
the centre sphere's position BEFORE inflation to the particle's position
before inflation, and particles are binned by that (Lagrangian) distance
``r``.  The centre sphere is excluded.  Shell ``k`` holds the particles with
``k W <= r < (k+1) W``; shells run from the centre out to ``r_out``.

Per shell the profile holds the mean ``d_r``, its standard error
(sample standard deviation / sqrt(count), NaN when count < 2), the count and
the mean radius of the particles in the shell (``r_mean``, the better
abscissa for a fit because the number of particles grows like ``r**2``
across a shell).

All lengths in LAMMPS ``units lj`` ("lj length").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from numpy.typing import NDArray

from kappamap import shellnoise
from kappamap.dump import Dump, read_dump
from kappamap.files import InputError, atomic_path

__all__ = [
    "RadialDisplacement",
    "ShellAverage",
    "Slab",
    "radial_displacement",
    "find_inflated",
    "shell_average",
    "estimate_r_out",
    "z_slab",
    "profile_dataset",
    "profile_from_radial",
    "write_profile",
    "read_profile",
    "DEFAULT_SHELL_WIDTH",
    "DEFAULT_SLAB_HALF_WIDTH",
    "DEFAULT_WALL_EXCLUSION",
    "ProfileFormatError",
    "check_profile",
]

#: Shell width: one small-sphere diameter [lj length].
DEFAULT_SHELL_WIDTH = 1.0
#: Half thickness of the z = 0 slab: a slab one small-sphere diameter thick [lj length].
DEFAULT_SLAB_HALF_WIDTH = 0.5

#: Particles whose centre lies within this distance of the wall are left out of the
#: profile: one large-sphere diameter, i.e. the layer of spheres that touch the wall
#: [lj length].  See docs/error-model.md.
DEFAULT_WALL_EXCLUSION = 1.4

LENGTH_UNITS = "lj length"


class ProfileFormatError(ValueError):
    """A profile file lacks what this version needs (e.g. written before the error model)."""


@dataclass(frozen=True)
class RadialDisplacement:
    """Per-particle displacements about the centre sphere (centre excluded).

    Attributes
    ----------
    ids : ndarray, shape (n,)
        Atom ids, ascending.
    rel_before : ndarray, shape (n, 3)
        Positions before inflation relative to ``centre`` [lj length].
    displacement : ndarray, shape (n, 3)
        ``x_after - x_before`` [lj length].
    r : ndarray, shape (n,)
        ``|x_before - centre|`` [lj length].
    d_r : ndarray, shape (n,)
        Radial component of the displacement [lj length].
    radius_before : ndarray, shape (n,)
        Particle radii before inflation [lj length].
    centre : ndarray, shape (3,)
        Position of the centre sphere before inflation [lj length].
    centre_displacement : ndarray, shape (3,)
        Displacement of the centre sphere (zero if it is fixed) [lj length].
    r_in : float
        Radius of the centre sphere AFTER inflation [lj length].
    r_in_before : float
        Radius of the centre sphere before inflation [lj length].
    """

    ids: NDArray[np.int64]
    rel_before: NDArray[np.float64]
    displacement: NDArray[np.float64]
    r: NDArray[np.float64]
    d_r: NDArray[np.float64]
    radius_before: NDArray[np.float64]
    centre: NDArray[np.float64]
    centre_displacement: NDArray[np.float64]
    r_in: float
    r_in_before: float


@dataclass(frozen=True)
class ShellAverage:
    """Shell averages of ``d_r``; every array has shape (n_shells,).

    Attributes
    ----------
    edges : ndarray, shape (n_shells + 1,)
        Shell edges [lj length].
    r : ndarray
        Shell centres [lj length].
    r_mean : ndarray
        Mean ``r`` of the particles in each shell (NaN if empty) [lj length].
    r_std : ndarray
        Population standard deviation of ``r`` in each shell (NaN if empty)
        [lj length]; with ``r_mean`` it lets a fit evaluate the model at the
        shell's first two moments (see :func:`kappamap.fit.fit_profile`).
    d_r : ndarray
        Mean radial displacement (NaN if empty) [lj length].
    d_r_sem : ndarray
        Standard error of the mean (NaN if count < 2) [lj length].
    count : ndarray of int
        Particles per shell.
    n_outside : int
        Particles with ``r`` beyond the last shell edge (not averaged).
    """

    edges: NDArray[np.float64]
    r: NDArray[np.float64]
    r_mean: NDArray[np.float64]
    r_std: NDArray[np.float64]
    d_r: NDArray[np.float64]
    d_r_sem: NDArray[np.float64]
    count: NDArray[np.int64]
    n_outside: int


@dataclass(frozen=True)
class Slab:
    """Particles of the slab ``|z - c_z| < half_width``; arrays of shape (m,).

    Attributes
    ----------
    x, y : ndarray
        Positions before inflation relative to the centre [lj length].
    d_r : ndarray
        Radial displacement [lj length].
    half_width : float
        Slab half thickness [lj length].
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    d_r: NDArray[np.float64]
    half_width: float


def _as_dump(d: Dump | str | Path) -> Dump:
    return d if isinstance(d, Dump) else read_dump(d)


def find_inflated(before: Dump, after: Dump) -> int:
    """Atom id of the inflated sphere: the one sphere whose ``radius`` differs between the dumps.

    Raises
    ------
    InputError
        If a dump has no ``radius`` column, or not exactly one radius changed.
    """
    if "radius" not in before.atoms.columns or "radius" not in after.atoms.columns:
        raise InputError("the dumps have no 'radius' column to find the inflated sphere; pass its id")
    if not np.array_equal(before.ids, after.ids):
        raise InputError("dumps hold different atom ids")
    changed = before.ids[before.column("radius") != after.column("radius")]
    if len(changed) != 1:
        listed = ", ".join(str(i) for i in changed[:5]) + (", ..." if len(changed) > 5 else "")
        raise InputError(f"{len(changed)} spheres changed radius ({listed or 'none'}); "
                         "expected exactly one inflated sphere; pass its id")
    return int(changed[0])


def radial_displacement(
    before: Dump | str | Path, after: Dump | str | Path, centre_id: int | None = 1
) -> RadialDisplacement:
    """Match two dumps by atom id and compute radial displacements.

    Parameters
    ----------
    before, after : Dump or path
        Snapshots before and after inflation (columns ``x y z``, and
        ``radius`` in ``after`` for ``r_in``).
    centre_id : int or None
        Atom id of the inflated centre sphere; None finds it (:func:`find_inflated`).

    Returns
    -------
    RadialDisplacement

    Raises
    ------
    ValueError
        If the two dumps hold different atom ids, the centre id is missing, or
        a particle sits exactly on the centre.
    """
    b, a = _as_dump(before), _as_dump(after)
    if len(b.ids) != len(a.ids) or not np.array_equal(b.ids, a.ids):
        raise ValueError(
            f"dumps hold different atoms ({len(b.ids)} vs {len(a.ids)} ids, or different ids)"
        )
    ids = b.ids
    if centre_id is None:
        centre_id = find_inflated(b, a)
    pos_b, pos_a = b.positions, a.positions  # both sorted by id, hence aligned
    where = np.searchsorted(ids, centre_id)
    if where >= len(ids) or ids[where] != centre_id:
        raise ValueError(f"centre atom id {centre_id} not in the dumps")
    centre = pos_b[where].copy()
    centre_disp = pos_a[where] - pos_b[where]
    radius_a = a.column("radius") if "radius" in a.atoms.columns else None
    radius_b = b.column("radius") if "radius" in b.atoms.columns else None
    r_in = float(radius_a[where]) if radius_a is not None else math.nan
    r_in_before = float(radius_b[where]) if radius_b is not None else math.nan
    keep = np.ones(len(ids), dtype=bool)
    keep[where] = False
    rel = pos_b[keep] - centre
    disp = pos_a[keep] - pos_b[keep]
    r = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    if np.any(r == 0.0):
        raise ValueError("a particle sits exactly on the centre; its radial direction is undefined")
    d_r = np.einsum("ij,ij->i", disp, rel) / r
    rad_b = radius_b[keep] if radius_b is not None else np.zeros(len(r))
    return RadialDisplacement(
        ids=ids[keep], rel_before=rel, displacement=disp, r=r, d_r=d_r, radius_before=rad_b,
        centre=centre, centre_displacement=centre_disp, r_in=r_in, r_in_before=r_in_before,
    )


def shell_average(
    r: NDArray[np.float64], d_r: NDArray[np.float64], shell_width: float, r_out: float
) -> ShellAverage:
    """Average ``d_r`` in spherical shells of width ``shell_width`` from 0 to ``r_out``.

    Vectorised with ``np.bincount``; the variance is computed in two passes
    (deviations from the shell mean) so a large common displacement does not
    cancel catastrophically.

    Parameters
    ----------
    r : ndarray, shape (n,)
        Distances from the centre [lj length].
    d_r : ndarray, shape (n,)
        Radial displacements [lj length].
    shell_width : float
        Shell width ``W`` [lj length], > 0.
    r_out : float
        Outer radius [lj length]; there are ``ceil(r_out / W)`` shells (the
        last one may extend past ``r_out``).

    Returns
    -------
    ShellAverage
    """
    if not shell_width > 0:
        raise ValueError(f"shell_width must be > 0, got {shell_width}")
    if not r_out > 0:
        raise ValueError(f"r_out must be > 0, got {r_out}")
    r = np.asarray(r, dtype=float)
    d_r = np.asarray(d_r, dtype=float)
    n_shells = max(1, math.ceil(r_out / shell_width - 1e-12))
    edges = shell_width * np.arange(n_shells + 1, dtype=float)
    idx = np.floor(r / shell_width).astype(np.int64)
    inside = (idx >= 0) & (idx < n_shells)
    n_outside = int(np.count_nonzero(~inside))
    idx, ri, di = idx[inside], r[inside], d_r[inside]
    count = np.bincount(idx, minlength=n_shells)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(idx, weights=di, minlength=n_shells) / count
        r_mean = np.bincount(idx, weights=ri, minlength=n_shells) / count
        dev = di - mean[idx]
        ss = np.bincount(idx, weights=dev * dev, minlength=n_shells)
        sem = np.sqrt(ss / (count - 1) / count)
        rdev = ri - r_mean[idx]
        r_std = np.sqrt(np.bincount(idx, weights=rdev * rdev, minlength=n_shells) / count)
    mean = np.where(count > 0, mean, np.nan)
    r_mean = np.where(count > 0, r_mean, np.nan)
    r_std = np.where(count > 0, r_std, np.nan)
    sem = np.where(count >= 2, sem, np.nan)
    return ShellAverage(
        edges=edges, r=0.5 * (edges[:-1] + edges[1:]), r_mean=r_mean, r_std=r_std, d_r=mean, d_r_sem=sem,
        count=count.astype(np.int64), n_outside=n_outside,
    )


def estimate_r_out(dump: Dump | str | Path, centre: NDArray[np.float64]) -> float:
    """Estimate the wall radius as ``max_i(|x_i - centre| + radius_i)``.

    Particles pressed against the wall overlap it slightly (Hertzian contact),
    so the estimate exceeds the true wall radius by about that overlap.

    Parameters
    ----------
    dump : Dump or path
        A snapshot with ``x y z radius``.
    centre : ndarray, shape (3,)
        Centre [lj length].

    Returns
    -------
    float
        Estimated ``r_out`` [lj length].
    """
    d = _as_dump(dump)
    rel = d.positions - np.asarray(centre, dtype=float)
    return float(np.max(np.sqrt(np.einsum("ij,ij->i", rel, rel)) + d.column("radius")))


def _slab_from(rd: RadialDisplacement, half_width: float) -> Slab:
    sel = np.abs(rd.rel_before[:, 2]) < half_width
    return Slab(
        x=rd.rel_before[sel, 0].copy(), y=rd.rel_before[sel, 1].copy(), d_r=rd.d_r[sel].copy(),
        half_width=float(half_width),
    )


def z_slab(
    before: Dump | str | Path,
    after: Dump | str | Path,
    centre_id: int = 1,
    half_width: float = DEFAULT_SLAB_HALF_WIDTH,
) -> Slab:
    """Particles in the slab ``|z_before - c_z| < half_width`` (centre excluded).

    Parameters
    ----------
    before, after : Dump or path
        Snapshots before and after inflation.
    centre_id : int
        Atom id of the centre sphere.
    half_width : float
        Slab half thickness [lj length]; the default 0.5 gives a slab one
        small-sphere diameter thick.

    Returns
    -------
    Slab
        ``x, y`` relative to the centre and ``d_r``, for a scatter colour map.
    """
    return _slab_from(radial_displacement(before, after, centre_id), half_width)


def profile_dataset(
    before: Dump | str | Path,
    after: Dump | str | Path,
    *,
    shell_width: float = DEFAULT_SHELL_WIDTH,
    r_out: float | None = None,
    centre_id: int | None = 1,
    slab_half_width: float | None = DEFAULT_SLAB_HALF_WIDTH,
    wall_exclusion: float = DEFAULT_WALL_EXCLUSION,
) -> xr.Dataset:
    """Shell-averaged radial displacement profile as an ``xarray.Dataset``.

    Parameters
    ----------
    before, after : Dump or path
        Snapshots before and after inflation.
    shell_width : float
        Shell width [lj length].
    r_out : float, optional
        Wall radius [lj length].  If None it is estimated with
        :func:`estimate_r_out` on the ``before`` dump and the attribute
        ``r_out_estimated`` is 1.
    centre_id : int or None
        Atom id of the inflated centre sphere; None finds it as the one sphere
        whose radius changed (:func:`find_inflated`).
    slab_half_width : float or None
        If not None, the z = 0 slab (see :func:`z_slab`) is stored as variables
        ``slab_x, slab_y, slab_d_r`` on dimension ``slab``.
    wall_exclusion : float
        Particles with ``r > r_out - wall_exclusion`` (the layer at the wall)
        are left out of the shell averages and the covariance [lj length],
        >= 0; 0 keeps every particle.

    Returns
    -------
    xarray.Dataset
        Coordinate ``r`` (shell centres) and ``r_`` (the same values, second
        dimension of the covariance); variables ``d_r``, ``d_r_sem`` (the
        standard error of the error model, sqrt of the diagonal of ``d_r_cov``),
        ``d_r_cov`` (dims ``("r", "r_")``, lj length**2, see
        :mod:`kappamap.shellnoise`), ``d_r_sem_independent``, ``d_r_var_method``,
        ``count``, ``r_mean``, ``r_std``, ``r_lo``, ``r_hi`` (and the slab);
        attributes ``error_model``, ``error_model_reason``,
        ``error_model_shrinkage``, ``wall_exclusion``, ``n_wall_excluded``, ``r_out``,
        ``r_out_estimated``, ``r_out_source``, ``r_in`` (inflated centre radius,
        from the AFTER dump), ``r_in_before``, ``shell_width``, ``centre_id``,
        ``centre_x/y/z``, ``centre_displacement``, ``n_particles``,
        ``n_outside``, ``length_units``, and per dump the ``*_frame``,
        ``*_n_frames`` and ``*_timestep`` that were read.

    Raises
    ------
    InputError
        If ``r_out`` leaves particles beyond the outermost shell: their
        displacements would be dropped silently.
    """
    b, a = _as_dump(before), _as_dump(after)
    centre_source = "argument" if centre_id is not None else "the one sphere whose radius changed"
    if centre_id is None:
        centre_id = find_inflated(b, a)
    rd = radial_displacement(b, a, centre_id)
    estimated = r_out is None
    if estimated:
        r_out = estimate_r_out(b, rd.centre)
    n_shells = max(1, math.ceil(float(r_out) / shell_width - 1e-12))
    n_outside = int(np.count_nonzero(rd.r >= n_shells * shell_width))
    if n_outside:
        raise InputError(
            f"r_out = {float(r_out):.6g} lj length leaves {n_outside} of {len(rd.r)} particles beyond "
            f"the outermost shell (farthest at r = {float(rd.r.max()):.6g} lj length); pass the wall "
            "radius (run.json derived.r_out) or omit it to estimate it from the before dump")
    ds = profile_from_radial(rd, float(r_out), shell_width=shell_width, centre_id=centre_id,
                             slab_half_width=slab_half_width, wall_exclusion=wall_exclusion,
                             r_out_estimated=estimated)
    ds.attrs.update(
        centre_id_source=centre_source,
        before_frame=b.frame, before_n_frames=b.n_frames, before_timestep=b.timestep,
        after_frame=a.frame, after_n_frames=a.n_frames, after_timestep=a.timestep,
    )
    return ds


def profile_from_radial(
    rd: RadialDisplacement,
    r_out: float,
    *,
    shell_width: float = DEFAULT_SHELL_WIDTH,
    centre_id: int = 1,
    slab_half_width: float | None = DEFAULT_SLAB_HALF_WIDTH,
    wall_exclusion: float = DEFAULT_WALL_EXCLUSION,
    r_out_estimated: bool = False,
) -> xr.Dataset:
    """The profile dataset of :func:`profile_dataset` from per-particle displacements.

    Parameters
    ----------
    rd : RadialDisplacement
        From :func:`radial_displacement` (or a surrogate of it, see
        :mod:`kappamap.surrogates`).
    r_out : float
        Wall radius [lj length].
    shell_width, centre_id, slab_half_width, wall_exclusion
        As in :func:`profile_dataset`.
    r_out_estimated : bool
        Whether ``r_out`` was estimated from the dump (recorded as an attribute).

    Returns
    -------
    xarray.Dataset
    """
    estimated = bool(r_out_estimated)
    if not (math.isfinite(wall_exclusion) and wall_exclusion >= 0):
        raise ValueError(f"wall_exclusion must be a finite length >= 0, got {wall_exclusion}")
    keep = rd.r <= float(r_out) - float(wall_exclusion)
    sa = shell_average(rd.r[keep], rd.d_r[keep], shell_width, float(r_out))
    noise = shellnoise.shell_covariance(rd.rel_before, rd.d_r, sa.edges, keep=keep,
                                        r_out=float(r_out))
    L = LENGTH_UNITS
    ds = xr.Dataset(
        data_vars={
            "d_r": ("r", sa.d_r, {"units": L, "long_name": "shell mean of the radial displacement"}),
            "d_r_sem": ("r", noise.sem, {
                "units": L,
                "long_name": "standard error of the shell mean of the radial displacement "
                             "(sqrt of the diagonal of d_r_cov)"}),
            "d_r_cov": (("r", "r_"), noise.cov, {
                "units": L + "^2",
                "long_name": "covariance of the shell means of the radial displacement "
                             f"({shellnoise.ERROR_MODEL}; NaN rows/columns for unusable shells)"}),
            "d_r_sem_independent": ("r", np.sqrt(noise.var_independent), {
                "units": L,
                "long_name": "independent-particle standard error of the shell mean "
                             "(sample std / sqrt(count); NaN if count < 2), for comparison"}),
            "d_r_var_method": ("r", noise.method.astype(np.int8), {
                "units": "dimensionless",
                "long_name": "how the variance of the shell mean was estimated",
                "flag_values": np.arange(4, dtype=np.int8),
                "flag_meanings": shellnoise.METHOD_MEANINGS}),
            "count": ("r", sa.count, {"units": "dimensionless",
                                      "long_name": "number of particles in the shell"}),
            "r_mean": ("r", sa.r_mean, {"units": L,
                                        "long_name": "mean distance from the centre of the "
                                                     "particles in the shell"}),
            "r_std": ("r", sa.r_std, {"units": L,
                                      "long_name": "standard deviation of the distance from the "
                                                   "centre of the particles in the shell"}),
            "r_lo": ("r", sa.edges[:-1], {"units": L, "long_name": "inner shell edge"}),
            "r_hi": ("r", sa.edges[1:], {"units": L, "long_name": "outer shell edge"}),
        },
        coords={"r": ("r", sa.r, {"units": L, "long_name": "shell centre (distance from the "
                                                           "centre sphere before inflation)"}),
                "r_": ("r_", sa.r, {"units": L, "long_name": "shell centre (second dimension "
                                                             "of d_r_cov)"})},
        attrs={
            "title": "kappamap radial displacement profile",
            "r_out": float(r_out),
            "r_out_estimated": int(estimated),
            "r_out_source": "estimated as max(|x_i - c| + radius_i) over the before dump"
            if estimated else "argument",
            "r_in": rd.r_in,
            "r_in_before": rd.r_in_before,
            "shell_width": float(shell_width),
            "centre_id": int(centre_id),
            "centre_id_source": "argument",
            "centre_x": float(rd.centre[0]),
            "centre_y": float(rd.centre[1]),
            "centre_z": float(rd.centre[2]),
            "centre_displacement": float(np.linalg.norm(rd.centre_displacement)),
            "n_particles": int(len(rd.r)),
            "n_outside": sa.n_outside,
            "wall_exclusion": float(wall_exclusion),
            "n_wall_excluded": int(np.count_nonzero(~keep)),
            "error_model": shellnoise.ERROR_MODEL,
            "error_model_reason": noise.reason,
            "error_model_shrinkage": float(noise.shrinkage),
            "length_units": L,
            "displacement_definition": "x_after - x_before, radial component along "
                                       "(x_before - c)/|x_before - c|, c = centre before inflation",
        },
    )
    if slab_half_width is not None:
        sl = _slab_from(rd, slab_half_width)
        ds["slab_x"] = ("slab", sl.x, {"units": L, "long_name": "x - c_x of slab particles (before)"})
        ds["slab_y"] = ("slab", sl.y, {"units": L, "long_name": "y - c_y of slab particles (before)"})
        ds["slab_d_r"] = ("slab", sl.d_r, {"units": L,
                                           "long_name": "radial displacement of slab particles"})
        ds.attrs["slab_half_width"] = float(slab_half_width)
    return ds


def write_profile(ds: xr.Dataset, path: str | Path) -> None:
    """Write a profile dataset to netCDF (netCDF4 engine), atomically (no half-written file).

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`profile_dataset`.
    path : str or Path
        Output ``.nc`` file.
    """
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")


def check_profile(ds: xr.Dataset, source: str = "profile") -> None:
    """Refuse a profile written before the error model (no ``d_r_cov``).

    Parameters
    ----------
    ds : xarray.Dataset
        A profile dataset.
    source : str
        Name of the file, for the message.

    Raises
    ------
    ProfileFormatError
        With a message saying how to rebuild the profile.
    """
    if "d_r_cov" not in ds.variables or "error_model" not in ds.attrs:
        raise ProfileFormatError(
            f"{source} has no shell covariance (d_r_cov): it was written before the error model "
            f"{shellnoise.ERROR_MODEL}. Rebuild it from the dumps with "
            f"'kappamap profile BEFORE.dump AFTER.dump --out PROFILE.nc' (or rerun the workflow's "
            f"analyse rule, e.g. 'snakemake --forcerun analyse')")


def read_profile(path: str | Path, *, require_covariance: bool = True) -> xr.Dataset:
    """Read a profile dataset written by :func:`write_profile` (fully loaded, file closed).

    Parameters
    ----------
    path : str or Path
        A ``.nc`` file.
    require_covariance : bool
        Refuse (``ProfileFormatError``) a file written before the error model.

    Returns
    -------
    xarray.Dataset
    """
    ds = xr.load_dataset(Path(path), engine="netcdf4")
    if require_covariance:
        check_profile(ds, str(path))
    return ds
