"""The comparison report: a real tiny run through ``ldbench run``, its report, and the statistics behind it."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ldbench.bench import cli, report
from ldbench.bench.report import document, figures, profiles, render, stats

TINY = """
description = "tiny run for the report tests"
sets = ["beam", "random[size=24]", "lift[rate=10]", "m-singular[per_decade=1]", "share[steps=3]", "dual-panda[rate=5]",
        "commanded-squeeze[steps=3]"]
chunk_size = 100
[timing]
sample = 8
rounds = 2
[invariance]
sample = 2
[[matrix]]
methods = ["s-inverse[c1=0,0.5]", "pinv", "nonsqueezing", "qp-osqp", "s-inverse-qp", "min-max"]
[[matrix]]
sets = ["dual-panda"]
methods = ["min-torque"]
[[matrix]]
sets = ["commanded-squeeze"]
methods = ["virtual-linkage[tension=instance,moment=instance]", "s-inverse[eps=instance]"]
[[matrix]]
sets = ["m-singular"]
methods = ["s-inverse[M=instance]"]
[[matrix]]
sets = ["share"]
methods = ["s-inverse[c1=instance]", "nonsqueezing[c1=instance]"]
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """``ldbench run`` on the tiny configuration; the run writes its report at the end."""
    base = tmp_path_factory.mktemp("report")
    config = base / "tiny.toml"
    config.write_text(TINY)
    out = base / "run"
    assert cli.main(["run", "--config", str(config), "--out", str(out), "--executor", "serial", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def markdown(run_dir) -> str:
    return (run_dir / "report.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def loaded(run_dir) -> report.RunData:
    return report.load_run(run_dir)


def _section(markdown: str, title: str) -> str:
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", markdown, re.S | re.M)
    assert match, f"section {title!r} is missing"
    return match.group(1)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]


def _table_rows(text: str, heading: str) -> list[list[str]]:
    """The body rows of the first Markdown table after the heading that starts with ``### heading``."""
    lines = text.split(f"### {heading}", 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    table = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        table.append(line)
    return [_cells(line) for line in table[2:]]


# --- the files ------------------------------------------------------------------------------------------

def test_run_writes_markdown_html_and_figures(run_dir):
    assert (run_dir / "report.md").is_file() and (run_dir / "report.html").is_file()
    svgs = sorted(p.stem for p in (run_dir / "figures").glob("*.svg"))
    pngs = sorted(p.stem for p in (run_dir / "figures").glob("*.png"))
    assert svgs and svgs == pngs


def test_every_link_and_image_in_markdown_resolves(run_dir, markdown):
    anchors = {render._md_anchor(h) for h in re.findall(r"^#+ (.+)$", markdown, re.M)}
    targets = re.findall(r"\]\(([^)\s]+)\)", markdown)
    assert targets
    for target in targets:
        if target.startswith("#"):
            assert target[1:] in anchors, target
        else:
            assert not re.match(r"[a-z]+://", target), f"{target}: the report must not point outside itself"
            assert (run_dir / target).is_file(), target
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", markdown)
    assert len(images) == len(list((run_dir / "figures").glob("*.svg")))


def test_html_is_one_self_contained_file(run_dir):
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    assert page.count("<script") == 1 and "<script>" in page, "one inline script (sorting), nothing loaded"
    assert "<link" not in page and "<img" not in page and " src=" not in page
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert "import(" not in page and "fetch(" not in page and "XMLHttpRequest" not in page
    assert page.count("<figure") == len(list((run_dir / "figures").glob("*.svg")))
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids)), "inlined figures must not share element ids"


def test_report_is_deterministic(run_dir, tmp_path):
    report.write_report(run_dir, tmp_path)
    assert (tmp_path / "report.md").read_text() == (run_dir / "report.md").read_text()
    for svg in (run_dir / "figures").glob("*.svg"):
        assert (tmp_path / "figures" / svg.name).read_text() == svg.read_text(), svg.name


# --- the sections ---------------------------------------------------------------------------------------

def test_sections_present_for_the_data_of_the_run(markdown):
    for title in ("Findings", "Appendix: provenance", "Summary per set", "Speed", "Performance profiles", "Singularity and stress sweeps",
                  "Trajectories", "Load sharing", "Commanded internal load", "Internal loading", "Invariance",
                  "Physical validation", "Notes"):
        _section(markdown, title)


def test_sections_without_data_are_left_out(loaded, tmp_path):
    only_beam = report.RunData(loaded.directory, loaded.meta, loaded.solutions[loaded.solutions["set"] == "beam"],
                               loaded.timings[loaded.timings["set"] == "beam"], pd.DataFrame())
    _, _, sections = report.build(only_beam, tmp_path)
    titles = [s.title for s in sections]
    assert "Appendix: provenance" in titles and "Summary per set" in titles
    for absent in ("Performance profiles", "Singularity and stress sweeps", "Trajectories", "Load sharing",
                   "Invariance", "Physical validation"):
        assert absent not in titles


def test_provenance_names_commit_machine_and_every_method_setting(markdown, loaded):
    text = _section(markdown, "Appendix: provenance")
    assert "commit" in text and "machine" in text and "`numpy`" in text
    rows = _table_rows(text, "Method configurations and the settings they ran with")
    assert [r[0].strip("`") for r in rows] == loaded.method_keys
    assert all(r[3] != "" for r in rows)


def _members(cell: str) -> list[str]:
    """The configurations of a summary row: one key, or a group's members listed in parentheses."""
    return re.findall(r"`([^`]+)`", cell)


def test_summary_has_one_row_per_answer_and_matches_the_data(markdown, loaded):
    text = _section(markdown, "Summary per set")
    assert "shift 1 µs" in text and "10 x the slowest" in text
    for name in loaded.sets:
        rows = loaded.solutions[loaded.solutions["set"] == name]
        table = _table_rows(text, f"Set {name} (")
        keys = [k for r in table for k in _members(r[0])]
        assert sorted(keys) == sorted(rows["method_key"].unique())
        groups = {tuple(g) for g in stats.identical_groups(rows)}
        for r in table:
            members = _members(r[0])
            if len(members) > 1:
                assert tuple(members) in groups and "identical answers" in r[0]
            for key in members:
                g = rows[rows["method_key"] == key]
                assert float(r[3]) == pytest.approx(100 * g["honest"].mean(), abs=0.05)
                assert float(r[1]) == pytest.approx(100 * (g["status"] == "solved").mean(), abs=0.05)
        sgm = [float(r[-1].split("–")[0]) for r in table if r[-1] != "–"]
        assert min(sgm) == 1.0  # normalised to the fastest
        csv = pd.read_csv(loaded.directory / "tables" / f"summary-{name}.csv", index_col=0)
        assert sorted(csv.index) == sorted(rows["method_key"].unique()) and "ref_gap_p95" in csv


def test_identical_answers_are_grouped_and_different_ones_are_not():
    base = {"instance": [0, 1], "status": ["solved", "solved"], "honest": [True, True], "within_limits": [True, True]}
    f = np.arange(24, dtype=float).reshape(2, 12)
    frames = []
    for key, shift in (("a", 0.0), ("b", 1e-12), ("c", 1e-6)):
        frame = pd.DataFrame({**base, "method_key": key})
        frames.append(pd.concat([frame, pd.DataFrame(f + shift, columns=stats.F_COLS)], axis=1))
    assert stats.identical_groups(pd.concat(frames)) == [["a", "b"]]
    assert stats.group_label(["qp-osqp", "qp-cvxpy"]) == "QP stacks: 2 configurations, identical answers"


def test_load_sharing_s_inverse_follows_c1(markdown):
    # eq. 22: Phi = [c1 inv(L1); c2 inv(L2)] gives arm 1 the share c1 of the net force, exactly
    table = _table_rows(_section(markdown, "Load sharing"), "Set share")
    row = next(r for r in table if r[0] == "`s-inverse[c1=instance]`")
    assert float(row[-1]) < 1e-9
    fixed = next(r for r in table if r[0] == "`s-inverse`")
    assert float(fixed[1]) == pytest.approx(0.5)


def test_internal_loading_names_each_definition_and_the_beam_reverses_the_verdict(markdown, run_dir):
    """Static beam by hand (tests/test_internal_loading.py): the S-inverse's opposed wrist couples are 0 under
    the virtual stick and 24.525 N·m of non-squeezing torque and of bending in the virtual link; the
    non-squeezing method (pinv's answer there) the reverse."""
    text = _section(markdown, "Internal loading")
    for name in ("Erhart and Hirche", "Williams and Khatib", "Uchiyama and Dauchez", "eps at c1 = 1/2"):
        assert name in text
    header = ["ns_force", "ns_torque", "vs_force", "vs_torque", "vl_tension", "vl_shear", "vl_torsion", "vl_bending"]
    table = {r[0].strip("`"): dict(zip(["key", *header, "squeeze", "free"], r)) for r in _table_rows(text, "Set beam")}
    s_inv, ns = table["s-inverse"], table["nonsqueezing"]
    assert float(s_inv["ns_torque"]) == pytest.approx(24.5) and float(s_inv["vl_bending"]) == pytest.approx(24.5)
    assert s_inv["vs_torque"] == "0" and s_inv["free"] == "vs"
    assert float(ns["vs_torque"]) == pytest.approx(24.5) and ns["free"] == "ns"
    share = {r[0].strip("`"): r[-1] for r in _table_rows(text, "Set share")}
    assert share["nonsqueezing[c1=instance]"] == "ns"  # measured against the share the instance asks for
    assert (run_dir / "figures" / "internal-loading-definitions.svg").is_file()
    notes = _section(markdown, "Notes")
    assert "On `beam` the two definitions reverse each other's verdict" in notes
    assert re.search(r"free under the virtual stick .*`s-inverse`", notes)


def test_commanded_load_only_the_commanding_methods_follow_it(markdown, run_dir):
    """commanded-squeeze[steps=3]: squeezes 0, 50 and 100 N on three objects; the two methods that read the
    command carry it exactly, the others carry none of it (largest deviation 100 N), and on the limited object
    (bounds 58.86 N) the command breaks the limits at 100 N: 2 of 3 answers there within the limits."""
    table = {r[0].strip("`"): r for r in _table_rows(_section(markdown, "Commanded internal load"),
                                                      "Set commanded-squeeze")}
    for key in ("virtual-linkage[moment=instance,tension=instance]", "s-inverse[eps=instance]"):
        assert table[key][2] == "yes" and float(table[key][1]) < 1e-6 and float(table[key][-1]) == pytest.approx(66.7)
    assert table["pinv"][2] == "no" and float(table["pinv"][1]) == pytest.approx(100.0)
    assert float(table["min-max"][-1]) == 100.0
    assert float(table["s-inverse[eps=instance]"][3]) == pytest.approx(24.5)  # its own wrist couples stay
    assert (run_dir / "figures" / "commanded-commanded-squeeze.svg").is_file()


def test_notes_quote_effort_and_utilisation_from_the_data(markdown, loaded):
    notes = _section(markdown, "Notes")
    rows = loaded.solutions[loaded.solutions["set"] == "dual-panda"]
    wide = rows.pivot_table(index="instance", columns="method_key", values="tau_effort")
    ratio = float(np.median(wide["pinv"] / wide["min-torque"]))
    assert f"on `dual-panda` `pinv` {document.fmt(ratio)}x" in notes and ratio > 1
    rows = loaded.solutions[(loaded.solutions["set"] == "random") & (loaded.solutions["status"] == "solved")]
    wide = rows.pivot_table(index="instance", columns="method_key", values="utilisation").dropna()
    line = next(l for l in notes.splitlines() if l.startswith("- On `random` the minimum-norm solution"))
    assert f"`pinv` {document.fmt(float(wide['pinv'].median()))} against {document.fmt(float(wide['min-max'].median()))}" in line


def test_breakdown_table_names_every_method_of_the_sweep(markdown, loaded):
    table = _table_rows(_section(markdown, "Singularity and stress sweeps"), "Set m-singular")
    rows = loaded.solutions[loaded.solutions["set"] == "m-singular"]
    assert [r[0].strip("`") for r in table] == sorted(rows["method_key"].unique())
    by_key = {r[0].strip("`"): r for r in table}
    assert by_key["s-inverse"][1] == "none"  # the proposed M: det S = 1 on the whole sweep
    assert by_key["s-inverse[M=instance]"][1] != "none"  # det(M N) = (1 - s)^6 -> 0


def test_notes_are_backed_by_numbers(markdown):
    notes = [l for l in _section(markdown, "Notes").splitlines() if l.startswith("- ")]
    assert notes
    assert all(re.search(r"\d", n) for n in notes)


def test_trajectory_table_has_rates_per_method(markdown):
    text = _section(markdown, "Trajectories")
    table = _table_rows(text, "Set lift, trajectory")
    header_line = next(l for l in text.splitlines() if l.startswith("| method | trajectory"))
    assert "largest force rate (N/s)" in header_line
    assert all(float(r[2]) >= 0 for r in table)


def test_report_command_and_bad_directory(run_dir, tmp_path):
    out = tmp_path / "elsewhere"
    assert cli.main(["report", str(run_dir), "--out", str(out)]) == 0
    assert (out / "report.html").is_file() and (out / "figures").is_dir()
    r = subprocess.run([sys.executable, "-m", "ldbench.bench.cli", "report", str(tmp_path / "missing")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "missing" in r.stderr


# --- the statistics, against hand-derived values ------------------------------------------------------------

def test_shifted_geometric_mean_hand_values():
    assert profiles.shifted_geometric_mean([1.0, 3.0], 1.0) == pytest.approx(math.sqrt(2 * 4) - 1)
    assert profiles.shifted_geometric_mean([5.0], 1.0) == pytest.approx(5.0)
    assert profiles.shifted_geometric_mean([2.0, 8.0], 0.0) == pytest.approx(4.0)
    assert math.isnan(profiles.shifted_geometric_mean([np.nan], 1.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(1e-3, 1e6), min_size=1, max_size=20), st.floats(0.0, 10.0), st.floats(0.1, 100.0))
def test_shifted_geometric_mean_is_a_mean_that_scales(values, shift, scale):
    m = profiles.shifted_geometric_mean(values, shift)
    assert min(values) * (1 - 1e-9) <= m <= max(values) * (1 + 1e-9)
    scaled = profiles.shifted_geometric_mean([scale * v for v in values], scale * shift)
    assert scaled == pytest.approx(scale * m, rel=1e-9)


def test_performance_profile_hand_values():
    costs = np.array([[1.0, 2.0], [2.0, 1.0], [1.0, np.inf], [np.nan, np.inf]])
    r = profiles.performance_ratios(costs)
    np.testing.assert_array_equal(r[:3], [[1, 2], [2, 1], [1, np.inf]])
    assert np.isinf(r[3]).all()  # every method failed: no best
    rho = profiles.profile(r, [1.0, 2.0, 1e9])
    np.testing.assert_allclose(rho, [[0.5, 0.25], [0.75, 0.5], [0.75, 0.5]])


def test_failures_are_charged_ten_times_the_slowest_success():
    charged, charge = profiles.charge_failures([[1.0, 4.0], [2.0, np.nan]], [[False, True], [False, False]])
    assert charge == 20.0
    np.testing.assert_array_equal(charged, [[1.0, 20.0], [2.0, 20.0]])


def _curve(residual, force, bad=None):
    n = len(residual)
    return pd.DataFrame({"residual": residual, "force": force, "torque": np.ones(n),
                         "bad_status": bad if bad is not None else [""] * n}, index=[1.0, 0.1, 0.01, 0.001][:n])


def test_breakdown_point_rules():
    assert stats.breakdown_point(_curve([0, 0, 0, 0], [1, 2, 3, 4])).value is None
    assert stats.breakdown_point(_curve([0, 0, 1e-5, 0], [1, 2, 3, 4])).value == 0.01
    b = stats.breakdown_point(_curve([0, np.nan, 0, 0], [1, np.nan, 1, 1], ["", "failed", "", ""]))
    assert b.value == 0.1 and "failed" in b.reason
    assert stats.breakdown_point(_curve([0, 0, 0, 0], [1, 2, 30, 40])).value == 0.01  # 15x jump
    assert stats.breakdown_point(_curve([0, 0, 0, 0], [1, 2, 18, 40])).value is None   # 9x: smooth growth
    # an honest infeasible verdict (no solved answer, no bad status) is not a breakdown
    assert stats.breakdown_point(_curve([0, 0, np.nan, 0], [1, 1, np.nan, 1])).value is None
    # changes among round-off-sized values are not jumps
    assert stats.breakdown_point(_curve([0, 0, 0, 0], [0.0, 1e-14, 0.0, 3e-13])).value is None


def test_trajectory_rates_of_a_linear_ramp():
    t = np.linspace(0.0, 1.0, 11)
    rows = pd.DataFrame({"t": t, **{f"f{j}": np.zeros_like(t) for j in range(12)}})
    rows["f2"] = 3.0 * t      # arm 1 force grows 3 N/s
    rows["f9"] = -0.5 * t     # arm 2 wrist torque grows 0.5 N·m/s
    rates = stats.trajectory_rates(rows)
    assert rates["force_rate"] == pytest.approx(3.0)
    assert rates["torque_rate"] == pytest.approx(0.5)


# --- figures --------------------------------------------------------------------------------------------

def test_palette_is_stable_and_distinct():
    keys = [f"m{i:02d}" for i in range(60)]
    a, b = figures.Palette(keys), figures.Palette(list(reversed(keys)))
    assert all(a.style(k) == b.style(k) for k in keys)
    assert len({a.color(k) for k in keys[:24]}) == 24
    assert len({a.style(k) for k in keys}) == 60  # beyond the colours, style and marker still differ
    # one colour per family, the same in every report; the members of a family differ in line and marker
    p = figures.Palette(["qp-osqp", "qp-qpsolvers[solver=daqp]", "qp-qpsolvers[solver=quadprog]", "pinv"])
    q = figures.Palette(["qp-qpsolvers[solver=quadprog]", "s-inverse", "qp-qpsolvers[solver=daqp]"])
    assert p.color("qp-qpsolvers[solver=daqp]") == p.color("qp-qpsolvers[solver=quadprog]") == q.color("qp-qpsolvers[solver=daqp]")
    assert p.style("qp-qpsolvers[solver=daqp]") != p.style("qp-qpsolvers[solver=quadprog]")
    assert len({p.color(k) for k in ("qp-osqp", "qp-qpsolvers[solver=daqp]", "pinv")}) == 3


def test_figure_legend_names_each_method_and_axes_carry_units():
    palette = figures.Palette(["pinv", "s-inverse"])
    panel = figures.Panel("t", "time t (s)", "|F1| (N)", [figures.Series([0, 1], [1, 2], key="pinv"),
                                                         figures.Series([0, 1], [2, 3], key="s-inverse")])
    fig = figures.line_panels([panel], palette, ncols=1)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["pinv", "s-inverse"]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time t (s)" and ax.get_ylabel() == "|F1| (N)"
    assert ax.get_xscale() == "linear"
    figures.plt.close(fig)


def test_log_axis_only_where_values_span_decades():
    assert figures.spans_decades([1e-12, 1.0])
    assert not figures.spans_decades([1.0, 50.0])
    assert not figures.spans_decades([0.0, 1e6])  # a zero cannot sit on a log axis


def test_decimate_keeps_spikes():
    x = np.arange(10_000.0)
    y = np.zeros_like(x)
    y[4321] = 7.0
    xd, yd = figures.decimate(x, y, max_points=200)
    assert len(xd) <= 220 and yd.max() == 7.0 and 4321.0 in xd


def test_speed_section_gives_ratios_to_the_suites_own_solver(markdown, loaded):
    text = _section(markdown, "Speed")
    block = text.split("### Set random", 1)[1].split("###", 1)[0]
    rows = {(c := _cells(line))[0].strip("`"): c for line in block.splitlines() if line.startswith("| `")}
    assert set(rows) == set(loaded.timings[loaded.timings["set"] == "random"]["method_key"])
    assert rows["s-inverse-qp"][4] == "1.00"
    t = loaded.timings[loaded.timings["set"] == "random"].set_index("method_key")
    ratio = t.loc["qp-osqp", "solve_us"] / t.loc["s-inverse-qp", "solve_us"]
    assert rows["qp-osqp"][4] == document.fmt(ratio)
    assert rows["qp-osqp"][5] == "–"  # no vectorised batch


def test_a_speed_note_names_the_failure_penalty_when_it_makes_a_method_slowest(loaded, tmp_path):
    """A method whose answers are not honest is charged the failure penalty in the shifted geometric mean;
    when that makes it the slowest, the note must say the factor is the penalty, not its solve time."""
    from ldbench.bench.report import figures
    from ldbench.bench.report.sections.context import Context
    from ldbench.bench.report.sections.notes import _notes_speed

    sol = loaded.solutions.copy()
    wrong = (sol["set"] == "random") & (sol["method_key"] == "pinv")
    sol.loc[wrong, "honest"] = False
    run = report.RunData(loaded.directory, loaded.meta, sol, loaded.timings, loaded.invariance,
                         loaded.timing_samples)
    notes = " ".join(_notes_speed(Context(run, figures.Palette(run.method_keys), tmp_path)))
    assert "`pinv`, whose shifted geometric mean is" in notes
    assert "100.0 % of its answers are not honest or break a limit" in notes and "failure penalty (10 x the slowest" in notes


# --- findings ------------------------------------------------------------------------------------------

def test_findings_open_the_report_each_with_a_number_and_a_link(markdown):
    lines = markdown.splitlines()
    assert lines[0].startswith("# ldbench report") and lines[2] and lines[4] == "## Findings"
    items = [line for line in _section(markdown, "Findings").splitlines() if line.startswith("- ")]
    assert 4 <= len(items) <= 10
    anchors = {render._md_anchor(h) for h in re.findall(r"^## (.+)$", markdown, re.M)}
    for item in items:
        assert re.search(r"\d", item), item
        link = re.search(r"\(\[[^]]+\]\(#([^)]+)\)\)$", item)
        assert link and link.group(1) in anchors, item
    assert markdown.index("## Appendix: provenance") > markdown.index("## Notes")


def test_per_call_finding_quotes_the_timings(markdown, loaded):
    t = loaded.timings[loaded.timings["set"] == "random"].set_index("method_key")
    text = _section(markdown, "Findings")
    assert f"Per call on `random`, `s-inverse-qp` takes a median {document.fmt(t.loc['s-inverse-qp', 'solve_us'])} µs" in text
    ratio = t.loc["qp-osqp", "solve_us"] / t.loc["s-inverse-qp", "solve_us"]
    assert f"{document.fmt(ratio)}x" in text  # qp-osqp is the only other honest, limit-respecting answer there


def test_findings_hooks_are_collected_from_the_section_modules(loaded, tmp_path, monkeypatch):
    from ldbench.bench.report import sections
    from ldbench.bench.report.document import Finding
    from ldbench.bench.report.sections import invariance as inv_module

    hooks = sections.finding_hooks()
    names = [h.__module__.rsplit(".", 1)[1] for h in hooks]
    assert names[:2] == ["summary", "sweeps"] and "internal_loading" in names and "closed_loop" in names
    monkeypatch.setattr(inv_module, "findings", lambda ctx: [Finding("Invariance says 42.", "invariance"),
                                                             Finding("Nowhere 7.", "no-such-section")], raising=False)
    _, _, built = report.build(loaded, tmp_path)
    assert built[0].title == "Findings"
    texts = [f.text for f in built[0].blocks[0].items]
    assert "Invariance says 42." in texts and "Nowhere 7." not in texts


def test_speed_rankings_count_an_answer_outside_the_limits_as_a_failure():
    rows = pd.DataFrame({"instance": [0, 0, 1, 1], "method_key": ["a", "b", "a", "b"],
                         "status": ["solved", "solved", "infeasible", "solved"],
                         "honest": [True, True, True, True], "within_limits": [False, True, False, True]})
    failed = stats._failures(rows)
    assert bool(failed.loc[0, "a"]) and not bool(failed.loc[0, "b"])
    assert not bool(failed.loc[1, "a"])  # an honest infeasible verdict is not a broken limit
