"""Read and write LAMMPS text dumps (``dump custom`` / ``write_dump custom``).

Columns are found by name from the ``ITEM: ATOMS`` header, so the order of the
columns and of the atoms does not matter.  A file with several frames (a
trajectory) gives its last frame; :class:`Dump` records which one was read.  Values are parsed as float64; dumps
written by kappamap use ``%.17g`` and so round-trip exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from kappamap.files import InputError, check_text_file


@dataclass(frozen=True)
class Dump:
    """One snapshot of a LAMMPS text dump.

    Attributes
    ----------
    timestep : int
        The ``ITEM: TIMESTEP`` value.
    box : ndarray, shape (3, 2)
        Box bounds (lo, hi) per dimension [length].
    atoms : pandas.DataFrame
        One row per atom, one column per dump column, indexed by ``id`` and
        sorted by it.
    frame : int
        Index (from 0) of this snapshot in its file.
    n_frames : int
        Number of snapshots in the file.
    """

    timestep: int
    box: np.ndarray
    atoms: pd.DataFrame = field(repr=False)
    frame: int = 0
    n_frames: int = 1

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` as a float array of shape (n_atoms,), sorted by atom id."""
        if name not in self.atoms.columns:
            raise KeyError(f"dump has no column {name!r}; it has {list(self.atoms.columns)}")
        return self.atoms[name].to_numpy()

    @property
    def ids(self) -> np.ndarray:
        """Atom ids, shape (n_atoms,), ascending."""
        return self.atoms.index.to_numpy()

    @property
    def positions(self) -> np.ndarray:
        """Positions, shape (n_atoms, 3) [length], rows sorted by atom id."""
        return self.atoms[["x", "y", "z"]].to_numpy()


class DumpError(InputError):
    """A file that is not a complete, finite LAMMPS text dump; the message names the file and line."""


def _frame_header(path: Path, lines: list[str], start: int) -> tuple[int, int, np.ndarray, list[str], int]:
    """Parse the header of the frame whose ``ITEM: TIMESTEP`` line is ``lines[start]``.

    Returns (timestep, n_atoms, box, columns, index of the first atom line).
    """
    header: dict[str, list[str]] = {}
    key = None
    i = start
    while i < len(lines):
        line = lines[i]
        i += 1
        if line.startswith("ITEM:"):
            key = line[5:].strip()
            if key.startswith("ATOMS"):
                columns = key.split()[1:]
                break
            if key.startswith("BOX BOUNDS"):
                key = "BOX BOUNDS"
            header[key] = []
        elif key is not None:
            header[key].append(line.strip())
    else:
        raise DumpError(f"{path}: line {start + 1}: frame has no 'ITEM: ATOMS' section; "
                        "not a complete LAMMPS text dump")
    try:
        timestep = int(header["TIMESTEP"][0])
        n_atoms = int(header["NUMBER OF ATOMS"][0])
        box = np.array([[float(v) for v in row.split()[:2]] for row in header["BOX BOUNDS"]])
    except (KeyError, IndexError, ValueError) as exc:
        raise DumpError(f"{path}: line {start + 1}: malformed dump header ({exc})") from None
    if box.shape != (3, 2):
        raise DumpError(f"{path}: line {start + 1}: BOX BOUNDS needs 3 rows of lo hi")
    return timestep, n_atoms, box, columns, i


def read_dump(path: str | Path) -> Dump:
    """Read the LAST snapshot of a LAMMPS text dump (the final state of a trajectory).

    Every frame's header is checked and its atom lines counted, so a file cut
    anywhere is refused; only the last frame's values are parsed.

    Parameters
    ----------
    path : str or Path
        A file written by ``dump custom`` or ``write_dump custom``; it must
        have an ``id`` column.

    Returns
    -------
    Dump
        Atoms sorted by id; ``frame`` and ``n_frames`` say which snapshot was read.

    Raises
    ------
    DumpError
        If the file is missing, empty, binary or not a LAMMPS text dump, has no
        ``id`` column, holds duplicate ids, fewer atom lines than a frame
        announces, a line with too few or too many values or that is cut (no
        final newline), or a value that is not a finite number.
    """
    path = check_text_file(path, "dump")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise DumpError(f"{path}: not a text file") from None
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    elif lines:
        raise DumpError(f"{path}: line {len(lines)}: the last line is cut (no final newline); "
                        "the file is incomplete")
    frames: list[tuple[int, int, np.ndarray, list[str], int]] = []
    i = 0
    while i < len(lines):
        if not lines[i].startswith("ITEM: TIMESTEP"):
            if not frames and not lines[i].strip():
                i += 1
                continue
            what = "not a LAMMPS text dump" if not frames else "expected 'ITEM: TIMESTEP' of the next frame"
            raise DumpError(f"{path}: line {i + 1}: {what}")
        header = _frame_header(path, lines, i)
        first, n_atoms = header[4], header[1]
        if first + n_atoms > len(lines):
            raise DumpError(f"{path}: frame {len(frames)} (timestep {header[0]}) announces {n_atoms} atoms, "
                            f"the file holds {len(lines) - first} atom lines; the file is incomplete")
        frames.append(header)
        i = first + n_atoms
    if not frames:
        raise DumpError(f"{path}: no 'ITEM: TIMESTEP'; not a LAMMPS text dump")
    timestep, n_atoms, box, columns, first = frames[-1]
    if "id" not in columns:
        raise DumpError(f"{path}: dump has no 'id' column (columns: {columns})")
    if n_atoms == 0:
        raise DumpError(f"{path}: the last frame holds 0 atoms")
    body = lines[first:first + n_atoms]
    n_col = len(columns)
    try:
        # one spare column catches lines with too many values
        values = pd.read_csv(io.StringIO("\n".join(body)), sep=r"\s+", header=None, dtype=np.float64,
                             names=range(n_col + 1), engine="c")
        grid = values.to_numpy()
        bad_rows = np.flatnonzero(~np.isfinite(grid[:, :n_col]).all(axis=1) | ~np.isnan(grid[:, n_col]))
    except ValueError:  # a token that is not a number: find it line by line below
        values, bad_rows = None, np.arange(len(body))
    for row in bad_rows:
        tokens = body[row].split()
        where = f"{path}: line {first + row + 1}"
        if len(tokens) != n_col:
            raise DumpError(f"{where}: {len(tokens)} values where the header names {n_col} columns")
        for name, token in zip(columns, tokens):
            try:
                number = float(token)
            except ValueError:
                number = math.nan
            if not math.isfinite(number):
                raise DumpError(f"{where}, column {name!r}: {token!r} is not a finite number")
    if values is None or len(values) != n_atoms:
        raise DumpError(f"{path}: the last frame's {n_atoms} atom lines could not be read as numbers")
    values = values.iloc[:, :n_col]
    values.columns = columns
    values["id"] = values["id"].astype(np.int64)
    if "type" in values:
        values["type"] = values["type"].astype(np.int64)
    values = values.set_index("id").sort_index()
    if not values.index.is_unique:
        raise DumpError(f"{path}: duplicate atom ids")
    return Dump(timestep=timestep, box=box, atoms=values, frame=len(frames) - 1, n_frames=len(frames))


def write_dump(path: str | Path, atoms: pd.DataFrame, box: np.ndarray, timestep: int = 0) -> None:
    """Write ``atoms`` (index ``id``) as a LAMMPS text dump with ``%.17g`` floats.

    Parameters
    ----------
    path : str or Path
        Output file.
    atoms : pandas.DataFrame
        One row per atom, indexed by integer ``id``; its columns become the dump columns.
    box : array_like, shape (3, 2)
        Box bounds [length].
    timestep : int
        Value of ``ITEM: TIMESTEP``.
    """
    box = np.asarray(box, dtype=float)
    table = atoms.reset_index()
    with Path(path).open("w") as fh:
        fh.write(f"ITEM: TIMESTEP\n{timestep}\nITEM: NUMBER OF ATOMS\n{len(table)}\n")
        fh.write("ITEM: BOX BOUNDS ff ff ff\n")
        for lo, hi in box:
            fh.write(f"{lo:.17g} {hi:.17g}\n")
        fh.write("ITEM: ATOMS " + " ".join(table.columns) + "\n")
        table.to_csv(fh, sep=" ", header=False, index=False, float_format="%.17g")
