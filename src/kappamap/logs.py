"""Logging set-up shared by the workflow's adapter scripts and the per-run CLI steps."""

from __future__ import annotations

import logging
from pathlib import Path


def log_to_file(path: str | Path, name: str = "kappamap", capture_warnings: bool = False) -> logging.Logger:
    """Send the ``kappamap`` loggers to ``path`` (appending) and return logger ``name``.

    With ``capture_warnings`` Python warnings (numpy, matplotlib, ...) go to the
    same file instead of stderr.
    """
    handler = logging.FileHandler(path, mode="a")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("kappamap")
    root.setLevel(logging.INFO)
    root.addHandler(handler)
    if capture_warnings:
        logging.captureWarnings(True)
        logging.getLogger("py.warnings").addHandler(handler)
    return logging.getLogger(name)
