"""Read the workflow configuration outside Snakemake (for the ``kappamap runs`` command).

Merges ``config/config.yaml`` with further config files the way Snakemake does
(nested mappings updated key by key) and fills the schema's defaults, so that
the run list and the protocol directory match what the workflow computes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"
DEFAULT_CONFIG = REPO / "config" / "config.yaml"


def merge(base: dict[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``update``, nested mappings merged key by key (in place)."""
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            merge(base[key], value)
        else:
            base[key] = value
    return base


def fill_defaults(config: dict[str, Any], schema: Mapping[str, Any]) -> dict[str, Any]:
    """Set the schema's ``default`` of every missing property, recursively (in place)."""
    for key, sub in schema.get("properties", {}).items():
        if key not in config and "default" in sub:
            config[key] = yaml.safe_load(yaml.safe_dump(sub["default"]))
        if isinstance(config.get(key), dict):
            fill_defaults(config[key], sub)
    return config


def load_config(configfiles: Sequence[str | Path] = (), base: str | Path = DEFAULT_CONFIG) -> dict[str, Any]:
    """The merged configuration with defaults, as the workflow sees it."""
    config = yaml.safe_load(Path(base).read_text()) or {}
    for path in configfiles:
        merge(config, yaml.safe_load(Path(path).read_text()) or {})
    return fill_defaults(config, yaml.safe_load(SCHEMA.read_text()))
