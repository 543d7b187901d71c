"""The conda environment lists the same packages and bounds as pyproject.toml."""

import re
import tomllib

import yaml

from conftest import REPO


def split(requirement: str) -> tuple[str, str]:
    match = re.match(r"^\s*([A-Za-z0-9_.\-]+(?:\[[^\]]+\])?)\s*(.*)$", requirement)
    name, spec = match.group(1), match.group(2)
    return name.lower().replace("_", "-"), ",".join(sorted(s.strip() for s in spec.split(",") if s.strip()))


def test_conda_env_matches_pyproject():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    wanted = dict(split(r) for r in project["dependencies"])
    env = yaml.safe_load((REPO / "envs" / "kappamap.yaml").read_text())
    listed = {}
    for dep in env["dependencies"]:
        items = dep["pip"] if isinstance(dep, dict) else [dep]
        for item in items:
            if item.startswith("-e"):
                continue
            name, spec = split(item)
            listed[name] = spec
    python = split(project["requires-python"].join(["python", ""]))
    assert listed.pop("python") == python[1]
    listed.pop("pip")
    assert listed == wanted


#: import name -> distribution name, where they differ.
DISTRIBUTION_OF_IMPORT = {"yaml": "pyyaml", "netCDF4": "netcdf4"}


def imported_top_level(package_dir):
    """Top-level module names imported anywhere under ``package_dir`` (absolute imports only)."""
    import ast

    names = set()
    for path in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_every_third_party_import_of_the_package_is_declared():
    import sys

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    declared = {split(r)[0].split("[")[0] for r in project["dependencies"]}
    third_party = {n for n in imported_top_level(REPO / "src" / "kappamap")
                   if n not in sys.stdlib_module_names and n != "kappamap"}
    assert third_party, "the import scan found nothing: the test would pass vacuously"
    missing = sorted(n for n in third_party if DISTRIBUTION_OF_IMPORT.get(n, n).lower() not in declared)
    assert not missing, f"imported by src/kappamap but not in pyproject.toml dependencies: {missing}"
