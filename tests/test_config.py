"""The config schema documents every key, and the default config satisfies it."""

import copy

import pytest
import yaml
from snakemake.utils import validate

from conftest import REPO

SCHEMA_PATH = str(REPO / "workflow" / "schemas" / "config.schema.yaml")
SCHEMA = yaml.safe_load(open(SCHEMA_PATH).read())


def leaves(schema, path=()):
    for key, sub in schema.get("properties", {}).items():
        if sub.get("type") == "object":
            yield from leaves(sub, (*path, key))
        yield (*path, key), sub


def test_every_key_has_description_unit_default_and_range():
    for path, sub in leaves(SCHEMA):
        name = ".".join(path)
        assert sub.get("description"), name
        assert sub.get("unit"), name
        assert "default" in sub, name
        types = sub.get("type") if isinstance(sub.get("type"), list) else [sub.get("type")]
        items = sub.get("items", {})
        if {"number", "integer"} & set(types) or items.get("type") in ("number", "integer"):
            bounds = {**sub, **items}
            assert {"minimum", "exclusiveMinimum"} & set(bounds), name
        if sub.get("type") == "object":
            assert sub.get("additionalProperties") is False, name


@pytest.mark.parametrize("name", ["config.yaml", "paper.yaml"])
def test_shipped_configs_are_valid(name):
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config.update(yaml.safe_load((REPO / "config" / name).read_text()))
    validate(copy.deepcopy(config), SCHEMA_PATH)


def test_defaults_fill_an_empty_config():
    config = {}
    validate(config, SCHEMA_PATH, set_default=True)
    assert config["simulation"]["force_tolerance"] == 1.0e-7
    assert config["sweep"]["phi"] == [0.65, 0.70]
