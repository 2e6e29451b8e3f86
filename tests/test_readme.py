"""The README's local links and images resolve (the committed reference report among them)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_links_and_images_resolve():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    local = [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and not t.startswith("#")]
    assert "reports/reference/report.md" in local
    assert any(t.startswith("reports/reference/figures/") for t in local)
    missing = [t for t in local if t and not (ROOT / t).exists()]
    assert not missing, missing


def test_reference_report_links_resolve():
    report = ROOT / "reports" / "reference" / "report.md"
    text = report.read_text(encoding="utf-8")
    targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if not t.startswith("#")]
    assert targets, "the reference report links its figures"
    missing = [t for t in targets if t and not (report.parent / t).exists()]
    assert not missing, missing
