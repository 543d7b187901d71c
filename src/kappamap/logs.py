"""Logging set-up shared by the workflow's adapter scripts and the per-run CLI steps."""

from __future__ import annotations

import logging
import sys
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
    _log_uncaught_exceptions(root)
    return logging.getLogger(name)


def _log_uncaught_exceptions(logger: logging.Logger) -> None:
    """An exception that ends the process goes to ``logger`` too, then to stderr as before: a failed
    adapter's log says why (Snakemake points to the log)."""
    previous = sys.excepthook
    if getattr(previous, "kappamap_logger", None) is logger:  # once per process
        return

    def hook(kind, value, traceback):
        if not issubclass(kind, KeyboardInterrupt):
            logger.error("failed: %s: %s", kind.__name__, value, exc_info=(kind, value, traceback))
        previous(kind, value, traceback)

    hook.kappamap_logger = logger
    sys.excepthook = hook
