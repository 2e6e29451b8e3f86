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


# --- the README's numbers come from the reference report ---------------------------------------------------

import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from ldbench.bench import cli  # noqa: E402
from ldbench.bench.report import document, readme  # noqa: E402

REFERENCE = ROOT / "reports" / "reference"


def test_readme_generated_part_matches_the_reference_report():
    """Every number the README quotes from a run is in its generated part, rebuilt here from the committed
    reference report (``python -m ldbench.bench.report.readme`` writes it)."""
    if not (REFERENCE / "tables").is_dir():
        pytest.skip("the committed reference report predates tables/; regenerate it (docs/report.md)")
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme.generated_part(text) == readme.generate(REFERENCE, "reports/reference")


@pytest.fixture(scope="module")
def small_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("readme") / "run"
    assert cli.main(["run", "--sets", "beam", "random[size=16]", "--methods", "pinv", "s-inverse", "s-inverse-qp",
                     "qp-osqp", "nonsqueezing", "--out", str(out), "--executor", "serial", "--no-invariance",
                     "--no-progress"]) == 0
    return out


def test_the_generated_part_quotes_the_report_and_its_table(small_report, tmp_path):
    part = readme.generate(small_report, "reports/x")
    md = (small_report / "report.md").read_text(encoding="utf-8")
    findings = [line for line in md.split("## Findings", 1)[1].split("\n## ", 1)[0].splitlines() if line.startswith("- ")]
    assert findings and all(f.replace("](#", "](reports/x/report.md#") in part for f in findings)
    csv = pd.read_csv(small_report / "tables" / "summary-random.csv", index_col=0)
    row = next(line for line in part.splitlines() if line.startswith("| `s-inverse-qp` |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == document.pct(csv.loc["s-inverse-qp", "success"])
    assert cells[8] == document.fmt(csv.loc["s-inverse-qp", "solve_us"])
    assert f"{document.fmt(csv.loc['s-inverse', 'ns_torque_median'])} N·m for `s-inverse`" in part
    page = tmp_path / "README.md"
    page.write_text(f"intro\n\n{readme.BEGIN.format(report='x')}\nold numbers\n{readme.END}\n\nrest\n")
    assert readme.update(page, small_report, "reports/x") and not readme.update(page, small_report, "reports/x")
    assert page.read_text().startswith("intro\n\n") and page.read_text().endswith("\n\nrest\n")
    assert readme.main(["--readme", str(page), "--report", str(small_report), "--check"]) == 1  # the link differs
