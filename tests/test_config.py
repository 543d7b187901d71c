"""The config schema documents every key, and the default config satisfies it."""

import copy
import re

import pytest
import yaml
from snakemake.utils import validate

from conftest import REPO

SCHEMA_PATH = str(REPO / "src" / "kappamap" / "schemas" / "config.schema.yaml")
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


@pytest.mark.parametrize("name", ["config.yaml", "paper.yaml", "size.yaml", "size-full.yaml",
                                  "size-pressure.yaml"])
def test_shipped_configs_are_valid(name):
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config.update(yaml.safe_load((REPO / "config" / name).read_text()))
    validate(copy.deepcopy(config), SCHEMA_PATH)


def test_size_study_sweeps_every_size_with_both_cases():
    """config/size.yaml (+ size-full.yaml): each N has the soft and the stiff case, both inflations, no duplicate."""
    from kappamap.sweep import read_extra_points, run_table

    for overlay, sizes in (([], {2000, 5000, 10000, 20000}), (["size-full.yaml"], {2000, 5000, 10000, 20000, 42876})):
        config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
        for name in ["size.yaml", *overlay]:
            config.update(yaml.safe_load((REPO / "config" / name).read_text()))
        runs = run_table(config["sweep"], read_extra_points(REPO / config["extra_points"]))
        assert set(runs.n_atoms) == sizes
        assert not runs.index.duplicated().any()
        cases = runs.groupby(["n_atoms", "k_n", "phi", "inflation"]).seed.nunique()
        assert set(cases.index.droplevel(0)) == {(2000.0, 0.647, 10.0), (2000.0, 0.647, 30.0),
                                                  (200000.0, 0.70, 10.0), (200000.0, 0.70, 30.0)}
        assert cases.xs(max(sizes), level="n_atoms").min() >= 3


def test_the_fixed_pressure_study_selects_fixed_pressure_curves_it_can_make():
    """config/size-pressure.yaml sets size_scaling.curves, and its sweep has one phi per size of
    each curve (the workflow's check before any job); the default sweep has five phis per size."""
    from kappamap.config import load_config
    from kappamap.sizescaling import phis_per_size_conflict
    from kappamap.sweep import read_extra_points, run_table

    def runs_of(config):
        return run_table(config["sweep"], read_extra_points(REPO / config["extra_points"])
                         if config["extra_points"] else None)

    base = REPO / "config" / "config.yaml"
    study = load_config([REPO / "config" / "size-pressure.yaml"], base=base)
    assert study["size_scaling"]["curves"] == "fixed-pressure"
    assert phis_per_size_conflict(runs_of(study)) == ""
    default = load_config([], base=base)
    assert default["size_scaling"]["curves"] == "fixed-phi"
    assert "has phi = 0.62, 0.63, 0.64, 0.66, 0.7" in phis_per_size_conflict(runs_of(default))


@pytest.mark.parametrize("value", ["fixed-N", "fixed_pressure", 1])
def test_a_bad_size_scaling_curves_value_is_refused_by_name(value):
    from snakemake.exceptions import WorkflowError

    from kappamap.config import validate_config
    from kappamap.files import InputError

    config = {"size_scaling": {"curves": value}}
    with pytest.raises(WorkflowError, match=r"(?s)Error validating config file.*'size_scaling'.*'curves'"):
        validate(copy.deepcopy(config), SCHEMA_PATH)
    with pytest.raises(InputError, match="config key size_scaling.curves: "):
        validate_config(config, SCHEMA)


def test_defaults_fill_an_empty_config():
    config = {}
    validate(config, SCHEMA_PATH, set_default=True)
    assert config["simulation"]["force_tolerance"] == 1.0e-7
    assert config["sweep"]["phi"] == [0.62, 0.63, 0.64, 0.66, 0.70]
    assert config["size_scaling"]["curves"] == "fixed-phi"


def test_schema_defaults_equal_the_default_config():
    """A key left out of config/config.yaml means the same as the value written there."""
    shipped = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    for path, sub in leaves(SCHEMA):
        value = shipped
        for key in path:
            value = value.get(key, {}) if isinstance(value, dict) else {}
        if value != {} and sub.get("type") != "object":
            assert value == sub["default"], ".".join(path)


README = (REPO / "config" / "README.md").read_text()


def test_config_readme_sweep_table_matches_the_schema():
    table = {m[0]: (m[1].strip(), m[2]) for m in re.findall(r"^\| `(\w+)` \| ([^|]+) \| `([^`]*)` \|",
                                                                README, flags=re.M)}
    sweep = SCHEMA["properties"]["sweep"]["properties"]
    assert set(table) == set(sweep)
    for key, sub in sweep.items():
        unit, default = table[key]
        assert unit == sub["unit"], key
        assert yaml.safe_load(default) == sub["default"], key


def test_config_readme_names_every_key_and_the_real_run_path():
    for path, _ in leaves(SCHEMA):
        assert f"`{path[-1]}`" in README or f"`{path[-1]}:`" in README, ".".join(path)
    from kappamap.sweep import PACK_KEYS

    paths = re.findall(r"`(results/runs/[^`]+)`", README)
    assert paths, "config/README.md must say where the runs are"
    for path in paths:
        parts = path.rstrip("/").split("/")
        assert parts[2] == "protocol~P", path  # every run lives under its protocol directory
        assert [p.split("~")[0] for p in parts[3:]] == list(PACK_KEYS), path
