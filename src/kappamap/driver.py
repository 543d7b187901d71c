"""Run LAMMPS input templates through the LAMMPS Python module (``python -m kappamap.driver``).

Started by :func:`kappamap.lammps.run_lammps`, on one or several MPI ranks
(``mpirun -np R python -m kappamap.driver ...``).  It executes the given
templates in order in one LAMMPS instance and, after each file:

- attaches the Hertz wall force law (:mod:`kappamap.wall`) to ``fix hertz_wall``
  (``fix external pf/callback``) if that fix exists: LAMMPS calls it on every
  rank with that rank's local atoms, so no communication is needed;
- checks that LAMMPS still holds exactly ``--expect-atoms`` atoms, and fails
  with an ``ERROR`` line in the LAMMPS log otherwise.

Command line: ``--log LOG --expect-atoms N --r-out R --k-n K [-var NAME VALUE]... SCRIPT...``
(extra LAMMPS arguments such as ``-sf omp -pk omp 2`` go after ``--lammps-args``).
"""

from __future__ import annotations

import argparse
import ctypes
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

WALL_FIX = "hertz_wall"


def load_mpi_library() -> None:
    """Load the ``mpich`` wheel's libmpi globally, so that liblammps finds it."""
    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:
        return
    for lib in files:
        if lib.name.startswith("libmpi.so."):
            ctypes.CDLL(str(lib.locate()), mode=ctypes.RTLD_GLOBAL)


def attach_wall(lmp: Any, r_out: float, k_n: float) -> None:
    """Make ``fix hertz_wall`` (``fix external pf/callback``) apply :func:`kappamap.wall.hertz_wall_forces`.

    Parameters
    ----------
    lmp : lammps.lammps
        The LAMMPS instance holding the fix.
    r_out, k_n : float
        Wall radius [lj length] and Hertz stiffness [lj pressure].
    """
    from .wall import hertz_wall_forces

    def wall_callback(_caller, _step, nlocal, _tag, x, fext):
        # x and fext hold this rank's local atoms; radii re-read: atoms migrate and get sorted
        radius = lmp.numpy.extract_atom("radius", nelem=nlocal)
        hertz_wall_forces(x[:nlocal], radius, r_out, k_n, out=fext[:nlocal])

    lmp.set_fix_external_callback(WALL_FIX, wall_callback, None)


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    lammps_args: list[str] = []
    if "--lammps-args" in argv:
        cut = argv.index("--lammps-args")
        argv, lammps_args = argv[:cut], argv[cut + 1:]
    parser = argparse.ArgumentParser(prog="python -m kappamap.driver")
    parser.add_argument("--log", required=True)
    parser.add_argument("--expect-atoms", type=int, required=True)
    parser.add_argument("--r-out", type=float, required=True, help="wall radius [lj length]")
    parser.add_argument("--k-n", type=float, required=True, help="Hertz stiffness [lj pressure]")
    parser.add_argument("-var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    parser.add_argument("scripts", nargs="+")
    return parser.parse_args(argv), lammps_args


def main(argv: list[str] | None = None) -> int:
    args, lammps_args = parse_args(sys.argv[1:] if argv is None else argv)
    load_mpi_library()
    from lammps import lammps

    cmdargs = ["-log", args.log, "-screen", "none", "-nocite", *lammps_args]
    for name, value in args.var:
        cmdargs += ["-var", name, value]
    lmp = lammps(cmdargs=cmdargs)
    status = 0
    try:
        for script in args.scripts:
            lmp.file(str(script))
            if lmp.has_id("fix", WALL_FIX):
                attach_wall(lmp, args.r_out, args.k_n)
            natoms = lmp.get_natoms()
            if natoms != args.expect_atoms:
                message = (f"kappamap: LAMMPS holds {natoms} atoms after {Path(script).name}, "
                           f"expected {args.expect_atoms}")
                lmp.command(f'print "ERROR: {message}"')
                print(f"ERROR: {message}", file=sys.stderr)
                status = 3
                break
    except Exception as error:  # LAMMPS errors arrive as exceptions; its ERROR line is in the log
        print(f"ERROR: {error}", file=sys.stderr)
        status = 2
    finally:
        # close the instance and finalise MPI (the driver may run under mpirun)
        lmp.finalize()
    return status


if __name__ == "__main__":
    sys.exit(main())
