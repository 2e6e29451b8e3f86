"""report.html in a real headless browser: it loads with no console errors and every figure has a size.

The page is loaded from a copy with a probe script placed first in its <head>: the probe records uncaught
errors, failed resource loads and console.error calls, and on load writes them and the rendered size of each
figure into the DOM, which Chromium's --dump-dom prints. Chromium's own log of console messages (stderr) is
checked as well. A broken page (a missing image, a throwing script, an empty figure) is the negative control.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from ldbench.bench import cli

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
BROWSER = next((path for path in map(shutil.which, BROWSERS) if path), None)
pytestmark = pytest.mark.skipif(
    BROWSER is None, reason="Chromium is not installed (Debian: apt-get install chromium); it renders report.html")

PROBE = """<script>(function () {
  var errors = [];
  var consoleError = console.error;
  console.error = function () {
    errors.push("console.error: " + Array.prototype.join.call(arguments, " "));
    return consoleError.apply(console, arguments);
  };
  window.addEventListener("error", function (e) {
    var t = e.target;
    if (t && t !== window && (t.src || t.href)) { errors.push("failed to load: " + (t.src || t.href)); }
    else { errors.push("uncaught: " + e.message); }
  }, true);
  window.addEventListener("unhandledrejection", function (e) { errors.push("unhandled rejection: " + e.reason); });
  window.addEventListener("load", function () {
    var figures = Array.prototype.map.call(document.querySelectorAll("figure"), function (f) {
      var g = f.querySelector("svg, img");
      var r = g ? g.getBoundingClientRect() : {width: 0, height: 0};
      return {id: f.id, width: r.width, height: r.height};
    });
    var box = function (el) { if (!el) { return null; } var r = el.getBoundingClientRect();
                              return {top: r.top, bottom: r.bottom, left: r.left, width: r.width}; };
    var findings = document.querySelector("#findings ul");
    var th = document.querySelector(".table-wrap th"), toc = document.querySelector("nav.toc");
    // sort the first summary table by its second column, twice (ascending, then descending)
    var sorted = null, table = document.querySelector("#summary table");
    if (table) {
      var head = table.querySelectorAll("thead th")[1];
      var column = function () { return Array.prototype.map.call(table.tBodies[0].rows, function (r) {
        return parseFloat(r.cells[1].textContent); }); };
      head.click(); var up = column(); head.click(); var down = column();
      sorted = {up: up, down: down, aria: head.getAttribute("aria-sort")};
    }
    var out = document.createElement("pre");
    out.id = "ldbench-probe";
    out.textContent = JSON.stringify({errors: errors, figures: figures, findings: box(findings),
      viewport: window.innerHeight, sorted: sorted,
      sticky: {th: th && getComputedStyle(th).position, toc: toc && getComputedStyle(toc).position,
               firstColumn: th && getComputedStyle(document.querySelector(".table-wrap td")).position}});
    document.body.appendChild(out);
  });
})();</script>"""


def render(page: Path, tmp_path: Path) -> tuple[dict, list[str]]:
    """Load ``page`` (with the probe) in headless Chromium; the probe's record and Chromium's console lines."""
    probed = tmp_path / f"probed-{page.parent.name}.html"
    text = page.read_text(encoding="utf-8")
    assert "<head>" in text
    probed.write_text(text.replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    profile = tmp_path / "chromium-profile"
    args = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", "--window-size=1280,900",
            "--virtual-time-budget=5000", "--dump-dom", probed.resolve().as_uri()]
    result = subprocess.run(args, capture_output=True, text=True, timeout=180)
    match = re.search(r'<pre id="ldbench-probe">(.*?)</pre>', result.stdout, re.S)
    assert match, f"the probe did not report (exit {result.returncode}): {result.stderr[-2000:]}"
    console = [line for line in result.stderr.splitlines() if ":CONSOLE" in line]
    return json.loads(html.unescape(match.group(1))), console


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("browser") / "run"
    args = ["run", "--sets", "beam", "random[size=12]", "lift[rate=5]", "share[steps=3]", "m-singular[per_decade=1]",
            "--methods", "s-inverse", "pinv", "qp-osqp", "--out", str(out), "--executor", "serial", "--no-progress",
            "--no-invariance"]
    assert cli.main(args) == 0
    return out


def test_report_loads_without_errors_and_every_figure_has_a_size(run_dir, tmp_path):
    record, console = render(run_dir / "report.html", tmp_path)
    assert record["errors"] == []
    assert console == []
    figures = record["figures"]
    assert len(figures) == len(list((run_dir / "figures").glob("*.svg"))) > 0
    for fig in figures:
        assert fig["width"] > 100 and fig["height"] > 50, fig


def test_findings_are_in_the_first_screen_and_tables_scroll_and_sort(run_dir, tmp_path):
    record, _ = render(run_dir / "report.html", tmp_path)
    box = record["findings"]
    assert box is not None and 0 < box["top"] < box["bottom"] <= record["viewport"], box
    assert record["sticky"] == {"th": "sticky", "toc": "sticky", "firstColumn": "sticky"}
    up, down = record["sorted"]["up"], record["sorted"]["down"]
    assert up == sorted(up) and down == sorted(down, reverse=True) and record["sorted"]["aria"] == "descending"
    # and the screenshot of the first screen shows the findings box (its background colour)
    shot = tmp_path / "first-screen.png"
    subprocess.run([BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                    f"--user-data-dir={tmp_path / 'shot-profile'}", "--window-size=1280,900", "--hide-scrollbars",
                    f"--screenshot={shot}", (run_dir / "report.html").resolve().as_uri()],
                   capture_output=True, timeout=180, check=True)
    import numpy as np
    from matplotlib import image

    pixels = (image.imread(shot)[..., :3] * 255).round().astype(int)
    findings_blue = np.all(pixels == (0xF4, 0xF8, 0xFC), axis=-1)
    assert findings_blue.sum() > 20000, "the findings box is not in the first screen"


def test_probe_catches_a_broken_page(run_dir, tmp_path):
    broken = tmp_path / "broken" / "report.html"
    broken.parent.mkdir()
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    page = page.replace("</body>", '<img src="missing.png"><figure id="empty"><svg width="0" height="0"></svg>'
                                   "</figure><script>notDefined();</script></body>")
    broken.write_text(page, encoding="utf-8")
    record, console = render(broken, tmp_path)
    assert any("missing.png" in e for e in record["errors"])
    assert any("notDefined" in e for e in record["errors"])
    assert any(f["id"] == "empty" and f["width"] == 0 for f in record["figures"])
    assert any("notDefined" in line for line in console)
