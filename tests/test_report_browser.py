"""The HTML report in a real headless browser (Debian's Chromium): every image decodes.

The page is opened from a copy of ``results/`` with a probe script appended,
so relative links (the run gallery's ``runs/...``) resolve as they would for
a reader who copied the directory. Runs in CI (CI=true, where .ci/run installs
Chromium and a missing browser fails the test); elsewhere it is skipped when no
``chromium`` is installed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import pytest

pytestmark = [pytest.mark.workflow, pytest.mark.browser]

IN_CI = os.environ.get("CI", "").lower() == "true"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

PROBE = """<script>
for (const img of document.images) img.loading = "eager";  // lazy images would never load headless
window.addEventListener("load", () => {
  const out = Array.from(document.images).map(img => ({
    src: img.getAttribute("src").startsWith("data:") ? "data:" : img.getAttribute("src"),
    ok: img.complete && img.naturalWidth > 0}));
  const pre = document.createElement("pre");
  pre.id = "kappamap-probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


@pytest.fixture(scope="module")
def chromium():
    if CHROMIUM is None:
        if IN_CI:
            pytest.fail("CI needs Debian's chromium for the report test (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return CHROMIUM


def probe(chromium: str, results) -> list[dict]:
    """Load ``results/report.html`` in headless Chromium; (src, decoded) of every image."""
    page = results / ".probe.html"
    page.write_text((results / "report.html").read_text().replace("</body>", PROBE + "</body>"))
    proc = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
         "--virtual-time-budget=30000", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=180)
    found = re.search(r'<pre id="kappamap-probe">(.*?)</pre>', proc.stdout, flags=re.S)
    assert found, f"the probe did not run (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
    return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))


def test_report_images_all_decode_in_chromium(chromium, tiny_sweep, tmp_path):
    results = tmp_path / "results"
    shutil.copytree(tiny_sweep / "results", results)
    page = (results / "report.html").read_text()
    images = probe(chromium, results)
    embedded = [i for i in images if i["src"] == "data:"]
    gallery = [i for i in images if i["src"] != "data:"]
    assert len(embedded) == 4 and len(gallery) == 8  # crossover, phase map, ensembles, scatter; one per run
    assert all(i["ok"] for i in images), [i for i in images if not i["ok"]]
    # the gallery is relative to the page: the copied directory is self-contained
    assert all(i["src"].startswith("runs/") for i in gallery)
    assert sorted(re.findall(r'<a href="([^"]+)"', page)) == sorted(i["src"] for i in gallery)
    # the probe sees a missing figure: it can fail
    (results / gallery[0]["src"]).unlink()
    broken = probe(chromium, results)
    assert [i["src"] for i in broken if not i["ok"]] == [gallery[0]["src"]]
