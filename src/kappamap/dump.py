"""Read and write LAMMPS text dumps (``dump custom`` / ``write_dump custom``).

Columns are found by name from the ``ITEM: ATOMS`` header, so the order of the
columns and of the atoms does not matter.  Values are parsed as float64; dumps
written by kappamap use ``%.17g`` and so round-trip exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd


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
    """

    timestep: int
    box: np.ndarray
    atoms: pd.DataFrame = field(repr=False)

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


def read_dump(path: str | Path) -> Dump:
    """Read the first snapshot of a LAMMPS text dump.

    Parameters
    ----------
    path : str or Path
        A file written by ``dump custom`` or ``write_dump custom``; it must
        have an ``id`` column.

    Returns
    -------
    Dump
        Atoms sorted by id.

    Raises
    ------
    ValueError
        If the file is not a LAMMPS text dump, has no ``id`` column, holds
        duplicate ids or fewer rows than it announces.
    """
    path = Path(path)
    with path.open() as fh:
        header: dict[str, list[str]] = {}
        key = None
        columns: list[str] | None = None
        n_lines = 0
        while True:
            line = fh.readline()
            if not line:
                raise ValueError(f"{path}: no 'ITEM: ATOMS' section; not a LAMMPS text dump")
            n_lines += 1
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
        try:
            timestep = int(header["TIMESTEP"][0])
            n_atoms = int(header["NUMBER OF ATOMS"][0])
            box = np.array([[float(v) for v in row.split()[:2]] for row in header["BOX BOUNDS"]])
        except (KeyError, IndexError, ValueError) as exc:
            raise ValueError(f"{path}: malformed dump header ({exc})") from exc
        if "id" not in columns:
            raise ValueError(f"{path}: dump has no 'id' column (columns: {columns})")
        table = pd.read_csv(
            fh, sep=r"\s+", header=None, names=columns, nrows=n_atoms, dtype=np.float64,
            engine="c",
        )
    if len(table) != n_atoms:
        raise ValueError(f"{path}: header announces {n_atoms} atoms, file holds {len(table)}")
    table["id"] = table["id"].astype(np.int64)
    if "type" in table:
        table["type"] = table["type"].astype(np.int64)
    table = table.set_index("id").sort_index()
    if not table.index.is_unique:
        raise ValueError(f"{path}: duplicate atom ids")
    return Dump(timestep=timestep, box=box, atoms=table)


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
