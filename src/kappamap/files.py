"""Input checks, atomic writes and JSON records shared by the package and the CLI.

Every check raises :class:`InputError` with a one-line message that names the
file and the problem; the ``kappamap`` console script prints it without a
traceback and exits with status 2.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = ["InputError", "check_input_file", "check_text_file", "check_output_file", "atomic_path", "json_safe",
           "write_json", "load_yaml"]


class InputError(ValueError):
    """A user input (file, option or table) that cannot be used; the message names it."""


def check_input_file(path: str | Path, what: str = "input") -> Path:
    """``path`` as a Path if it is a readable, non-empty regular file, else :class:`InputError`.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the message (e.g. ``"before dump"``).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: {what} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: {what} is a directory, not a file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: {what} is not readable (permission denied)")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: {what} is empty")
    return path


def check_text_file(path: str | Path, what: str = "input") -> Path:
    """Like :func:`check_input_file`, and the first 8 KiB hold no NUL byte (not a binary file)."""
    path = check_input_file(path, what)
    with path.open("rb") as fh:
        if b"\0" in fh.read(8192):
            raise InputError(f"{path}: {what} is a binary file, not text")
    return path


def check_output_file(path: str | Path, inputs: Sequence[str | Path] = ()) -> Path:
    """``path`` as a Path if it can be written and is none of ``inputs``, else :class:`InputError`."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{path}: output directory {parent} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: output is a directory")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{path}: output directory {parent} is not writable")
    for source in inputs:
        if Path(source).resolve() == path.resolve():
            raise InputError(f"{path}: output would overwrite the input {source}")
    return path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it when the block succeeds.

    A reader never sees a half-written file, and a failed write leaves the old
    file (if any) untouched and no temporary file behind.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def json_safe(value: Any) -> Any:
    """``value`` with numpy scalars made Python numbers and NaN/+-inf made None (JSON null), recursively."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_safe(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_json(path: str | Path, record: dict[str, Any]) -> None:
    """Write ``record`` as indented JSON (NaN/inf become null), atomically."""
    text = json.dumps(json_safe(record), indent=2, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def load_yaml(path: str | Path, what: str = "YAML file") -> Any:
    """Parse a YAML file; a syntax error becomes an :class:`InputError` naming the file and line."""
    path = check_input_file(path, what) if Path(path).exists() else Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: {what} does not exist") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: {what} is not a text file") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"{path}:{where}: YAML syntax error: {problem}") from None
