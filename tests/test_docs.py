"""The README and docs/ describe the software as it is: every module listed, links and
figures that resolve in a clone, no paths outside it, no work-history asides."""

import re
from pathlib import Path

import pytest

from conftest import REPO

PAGES = [REPO / "README.md", REPO / "config" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# pages written on other branches at the same time; checked like the others once they exist
PENDING = {"relaxation.md", "error-model.md", "fit.md"}


def test_readme_is_a_short_front_door():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    text = "\n".join(lines)
    for command in ("make sweep", "make test"):
        assert command in text


def test_layout_lists_every_module():
    text = (REPO / "README.md").read_text()
    layout = text.split("## Layout", 1)[1]
    listed = set(re.findall(r"`(\w+)`", layout))
    modules = {p.stem for p in (REPO / "src" / "kappamap").glob("*.py")} - {"__init__"}
    assert modules <= listed, sorted(modules - listed)
    for directory in ("workflow/rules", "src/kappamap/templates", "src/kappamap/schemas", "scripts", "profiles"):
        for path in (REPO / directory).iterdir():
            if path.suffix in (".smk", ".in", ".yaml") or path.is_dir():
                assert path.name.split(".")[0] in layout or path.name in layout, path


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_links_and_images_resolve(page):
    text = page.read_text()
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if re.match(r"^[a-z]+:", target):
            continue
        path = (page.parent / target).resolve()
        if path.name in PENDING and not path.exists():
            continue
        assert path.exists(), f"{page.name}: {target}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_paths_outside_the_clone_and_no_work_history(page):
    text = page.read_text()
    assert "../shared" not in text and "/work/" not in text
    for aside in ("last session", "earlier in the day", "the same evening", "earlier try", "today"):
        assert aside not in text.lower(), f"{page.name}: {aside!r}"
