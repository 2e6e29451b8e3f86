"""``ldbench simulate``: the run directory (simulation.parquet, provenance), resume by (scenario, method),
bad input, worker processes, and the report's Closed loop section."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from ldbench.bench.cli import main
from ldbench.bench.sim import episode, runner

SCENARIOS = ["lift-turn-panda[horizon=0.03]", "model-error-panda[horizon=0.03,loop=true]"]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    code = main(["simulate", "--scenario", *SCENARIOS, "--methods", "pinv", "s-inverse-qp", "--out", str(out),
                 "--no-report", "--no-progress", "--jobs", "1"])
    assert code == 0
    return out


def test_the_run_directory(simulated):
    frame = pd.read_parquet(simulated / runner.SIMULATION_FILE)
    assert list(frame.columns) == list(episode.COLUMNS)
    assert len(frame) == 2 * 2 * 31
    assert frame.groupby(["scenario", "method_key"]).size().to_dict() == {
        (s, m): 31 for s in SCENARIOS for m in ("pinv", "s-inverse-qp")}
    assert list(dict.fromkeys(frame["scenario"])) == SCENARIOS  # the order asked for
    assert (frame.groupby(["scenario", "method_key"])["step"].apply(lambda s: list(s) == list(range(31)))).all()
    for c in ("fc0", "fc11", "f0", "f11", "vs_force", "ns_force", "vl_tension", "vl_bending", "squeeze", "tau_ratio",
              "saturated", "solve_us", "pos_err", "rot_err", "t"):
        assert c in frame
    assert frame["method_hash"].str.len().eq(12).all()
    meta = json.loads((simulated / runner.SIMULATION_JSON).read_text())
    assert meta["state"] == "complete" and meta["rows"] == len(frame)
    assert meta["provenance"]["git"]["commit"] and "pin" in meta["provenance"]["packages"]
    assert set(meta["scenarios"]) == set(SCENARIOS)
    assert meta["scenarios"][SCENARIOS[1]]["model"]["mass_kg"] == pytest.approx(3.6)
    assert meta["methods"]["s-inverse-qp"]["capabilities"]
    assert not (simulated / "chunks").exists()


def test_resume_keeps_what_is_there_and_adds_what_is_asked(simulated, capsys):
    before = pd.read_parquet(simulated / runner.SIMULATION_FILE)
    assert main(["simulate", "--scenario", *SCENARIOS, "--methods", "pinv", "s-inverse-qp", "--out", str(simulated),
                 "--resume", "--no-report", "--no-progress", "--jobs", "1"]) == 0
    assert "0 episodes run, 4 kept" in capsys.readouterr().out
    after = pd.read_parquet(simulated / runner.SIMULATION_FILE)
    pd.testing.assert_frame_equal(before, after)
    assert main(["simulate", "--scenario", SCENARIOS[0], "--methods", "qp-osqp", "--out", str(simulated),
                 "--resume", "--no-report", "--no-progress", "--jobs", "1"]) == 0
    assert "1 episodes run, 0 kept" in capsys.readouterr().out
    grown = pd.read_parquet(simulated / runner.SIMULATION_FILE)
    assert len(grown) == len(before) + 31
    pd.testing.assert_frame_equal(grown[grown["method_key"] != "qp-osqp"].reset_index(drop=True), before)


def test_an_existing_run_is_not_overwritten(simulated, capsys):
    assert main(["simulate", "--scenario", SCENARIOS[0], "--methods", "pinv", "--out", str(simulated),
                 "--no-report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err


@pytest.mark.parametrize("args, words", [
    (["--scenario", "lift-turn-nowhere"], ["unknown", "lift-turn-panda"]),
    (["--scenario", "lift-turn-panda[rate=-5]"], ["rate=-5.0", "rate > 0"]),
    (["--methods", "s-inverse[c1=2]"], ["c1"]),
    (["--methods", "no-such-method"], ["no-such-method", "unknown"]),
    (["--jobs", "0"], ["--jobs 0", "jobs >= 1"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "never"
    assert main(["simulate", *args, "--out", str(out), "--no-report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ldbench: error:") and "Traceback" not in err
    for word in words:
        assert word in err
    assert not out.exists()


def test_worker_processes_give_the_same_rows(tmp_path):
    serial = runner.simulate(SCENARIOS, ["pinv"], tmp_path / "serial", progress=False, note=lambda s: None)
    parallel = runner.simulate(SCENARIOS, ["pinv"], tmp_path / "parallel", jobs=2, progress=False, note=lambda s: None)
    assert serial.ok and parallel.ok
    drop = ["solve_us"]  # a measurement, not a result
    pd.testing.assert_frame_equal(serial.frame.drop(columns=drop), parallel.frame.drop(columns=drop))


def test_the_report_shows_the_closed_loop(simulated, tmp_path):
    from ldbench.bench.report import write_report

    page = write_report(simulated, tmp_path / "report")
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Closed loop" in md and "## Summary per set" not in md
    for scenario in SCENARIOS:
        assert f"### Scenario {scenario}" in md
    figures = sorted(p.name for p in (tmp_path / "report" / "figures").glob("closed-loop-*"))
    assert len(figures) == 2 * len(SCENARIOS)  # SVG and PNG each
    html = page.read_text()
    assert "Closed loop" in html and "<svg" in html
    assert "| `pinv` |" in md and "| `s-inverse-qp` |" in md


def test_a_run_directory_gets_both(tmp_path):
    """`ldbench simulate --out` into a directory of `ldbench run`: one report with both parts."""
    out = tmp_path / "both"
    assert main(["run", "--sets", "beam", "--methods", "pinv", "--no-timing", "--no-invariance", "--executor",
                 "serial", "--out", str(out), "--no-report"]) == 0
    assert main(["simulate", "--scenario", SCENARIOS[0], "--methods", "pinv", "--out", str(out), "--jobs", "1"]) == 0
    md = (out / "report.md").read_text()
    assert "## Summary per set" in md and "## Closed loop" in md
    assert (out / "solutions.parquet").is_file() and (out / "simulation.parquet").is_file()


def test_list_shows_the_scenarios(capsys):
    assert main(["list", "scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("lift-turn-panda", "lift-turn-ur5", "model-error-panda", "heavy-panda", "squeeze-panda"):
        assert name in out


def test_the_section_reads_the_loop_off_a_pair_of_scenarios():
    """A scenario with the loop and the same one without: the section states the median ratio of the RMS
    internal-loading errors, over the methods that never saturate in either."""
    from ldbench.bench.report.sections.closed_loop import _findings

    rows = []
    for scenario, ns, vs in (("model-error-panda", 0.8, 1.0), ("model-error-panda[loop=true]", 0.08, 1.1)):
        for key in ("pinv", "s-inverse-qp"):
            rows.append({"scenario": scenario, "method_key": key, "saturated": 0.0, "pos_max": 1e-3,
                         "ns_force_rms": ns, "vs_force_rms": vs})
    rows.append({"scenario": "model-error-panda", "method_key": "s-inverse[c1=1.0]", "saturated": 0.25,
                 "pos_max": 2e-3, "ns_force_rms": 5.0, "vs_force_rms": 5.0})
    meta = {"scenarios": {
        "model-error-panda": {"name": "model-error-panda", "loop": False, "definition": "ns",
                              "options": {"rate": 1000.0, "loop": False}},
        "model-error-panda[loop=true]": {"name": "model-error-panda", "loop": True, "definition": "ns",
                                         "options": {"rate": 1000.0, "loop": True}}}}
    found = _findings(pd.DataFrame(rows), meta)
    assert any("`s-inverse[c1=1.0]` 25.0 %" in f and "0.00100 m against 0.00200 m" in f for f in found)
    assert any("multiplied by 0.100 in the non-squeezing definition (ns) and by 1.10" in f for f in found)


def test_a_directory_in_use_by_another_run_is_refused_at_once(tmp_path, capsys):
    """``simulate`` may write into a run directory, so it takes the same one-writer lock as ``ldbench run``."""
    from ldbench.bench.run.lock import RunLock

    out = tmp_path / "busy"
    out.mkdir()
    with RunLock(out):
        code = main(["simulate", "--scenario", SCENARIOS[0], "--methods", "pinv", "--out", str(out), "--no-report",
                     "--no-progress", "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "in use by another ldbench run" in err
    assert not (out / runner.SIMULATION_FILE).exists()
