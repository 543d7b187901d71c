"""Logging set-up shared by the workflow's adapter scripts."""

from __future__ import annotations

import logging
from pathlib import Path


def log_to_file(path: str | Path, name: str = "kappamap") -> logging.Logger:
    """Send the ``kappamap`` loggers to ``path`` (appending) and return logger ``name``."""
    handler = logging.FileHandler(path, mode="a")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("kappamap")
    root.setLevel(logging.INFO)
    root.addHandler(handler)
    return logging.getLogger(name)
