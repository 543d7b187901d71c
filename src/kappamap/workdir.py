"""One sweep per working directory: an atomic guard that dies with its owner.

Snakemake's own directory lock outlives a killed run (SIGKILL, lost node) and
then blocks the next run until ``--unlock``; the local profile therefore turns
it off, and this guard takes its place.  It is an exclusive ``fcntl.flock`` on
``.snakemake/kappamap.lock``: taking it is atomic (two sweeps started at the
same moment cannot both get it), and the kernel drops it when the owning
process ends, however it ends, so a stale guard cannot exist.  The file holds
the owner's pid, for the message only.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

__all__ = ["WorkdirBusy", "claim_workdir", "release_workdir", "GUARD_NAME"]

GUARD_NAME = Path(".snakemake") / "kappamap.lock"
"""The guard file, relative to the working directory."""

_held: dict[Path, IO[str]] = {}


class WorkdirBusy(RuntimeError):
    """Another live process holds the working directory's guard."""


def claim_workdir(workdir: str | Path) -> Path:
    """Take the guard of ``workdir`` for this process (again: no-op), or raise :class:`WorkdirBusy`.

    Parameters
    ----------
    workdir : path
        The workflow's working directory.

    Returns
    -------
    Path
        The guard file.
    """
    guard = (Path(workdir) / GUARD_NAME).resolve()
    if guard in _held:
        return guard
    guard.parent.mkdir(parents=True, exist_ok=True)
    fh = open(guard, "a+")  # never truncate: the owner's pid must stay readable
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        owner = fh.read().strip() or "unknown"
        fh.close()
        raise WorkdirBusy(
            f"another kappamap sweep (pid {owner}) is running in {Path(workdir).resolve()}; "
            "wait for it or stop it (the guard is released when that process ends)"
        ) from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    _held[guard] = fh
    return guard


def release_workdir(workdir: str | Path) -> None:
    """Release the guard of ``workdir`` if this process holds it (else do nothing)."""
    guard = (Path(workdir) / GUARD_NAME).resolve()
    fh = _held.pop(guard, None)
    if fh is not None:
        fh.seek(0)
        fh.truncate()
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()
