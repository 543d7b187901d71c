"""Read the workflow configuration outside Snakemake (for the ``kappamap runs`` command).

Merges ``config/config.yaml`` of the working directory with further config
files the way Snakemake does (nested mappings updated key by key), validates
the result against the workflow's schema and fills its defaults, so that the
run list and the protocol directory match what the workflow computes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from kappamap.files import InputError, load_yaml

SCHEMA = Path(str(resources.files("kappamap") / "schemas" / "config.schema.yaml"))
"""The config schema (package data of kappamap): description, unit, default and range of every key."""
DEFAULT_CONFIG = Path("config") / "config.yaml"
"""The base config, relative to the working directory, as the Snakefile's ``configfile:``."""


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


def validate_config(config: Mapping[str, Any], schema: Mapping[str, Any]) -> None:
    """Raise :class:`InputError` naming the key if ``config`` violates ``schema``."""
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: list(e.absolute_path))
    if errors:
        error = errors[0]
        key = ".".join(str(p) for p in error.absolute_path) or "(top level)"
        raise InputError(f"config key {key}: {error.message}")


def load_config(configfiles: Sequence[str | Path] = (), base: str | Path = DEFAULT_CONFIG) -> dict[str, Any]:
    """The merged, validated configuration with defaults, as the workflow sees it.

    Parameters
    ----------
    configfiles : sequence of path
        Config files merged over ``base`` in order (Snakemake's ``--configfile``).
    base : path
        The base config; by default ``config/config.yaml`` of the current directory.

    Raises
    ------
    InputError
        If a file is missing or not valid YAML (file and line named), or the
        merged config violates the schema (key named).
    """
    if not Path(base).is_file():
        raise InputError(f"{base}: no base config here; run in the workflow's directory or pass --directory")
    config = load_yaml(base, "config file") or {}
    for path in configfiles:
        update = load_yaml(path, "config file") or {}
        if not isinstance(update, Mapping):
            raise InputError(f"{path}: a config file must be a mapping of keys")
        merge(config, update)
    schema = yaml.safe_load(SCHEMA.read_text())
    validate_config(config, schema)
    return fill_defaults(config, schema)
