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
