"""Every call of a method has a time limit, a method that keeps timing out is cut off, and no kill of the
main process leaves worker processes behind."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from integrity_helpers import env, run, tiny_config

from ldbench.bench.run import config


@pytest.mark.parametrize("executor, c", [("serial", False), ("process", False), ("process", True)])
def test_a_hang_in_prepare_or_reset_is_a_timeout(adversaries, tmp_path, executor, c):
    """Python code is interrupted by SIGALRM; code that blocks it (like C) is stopped by the watchdog."""
    hangs = {where: f"a-slow[where={where},seconds=30,c={str(c).lower()}]" for where in ("prepare", "reset")}
    cfg = tiny_config([*hangs.values(), "a-honest"], sets=("beam",), time_limit_s=0.3, prepare_time_limit_s=0.3,
                      limits={"consecutive_timeouts": 1})
    t0 = time.perf_counter()
    out = run(cfg, tmp_path / "r", adversaries, executor=executor, jobs=1)
    assert time.perf_counter() - t0 < 25  # one timeout of 0.3 s (+ grace) each, not 30 s
    sol = out.results.solutions
    word = "did not return within" if c else "interrupted after"
    for where in hangs:
        rows = sol[sol.method_key.str.contains(f"where={where}", regex=False)].sort_values("instance")
        assert (rows.status == "timeout").all() and len(rows) == 3
        assert rows.message.iloc[0].startswith(f"{where} {word}"), rows.message.iloc[0]
        assert (rows.message.iloc[1:] == "skipped after 1 consecutive timeouts").all()
    assert (sol[sol.method_key == "a-honest"].status == "solved").all() and out.complete


def test_a_hang_in_solve_batch_while_timed_is_a_timeout(adversaries, tmp_path):
    cfg = tiny_config(["a-slow[where=solve_batch,seconds=30,c=true]", "a-honest"], sets=("random",),
                      timing=True, time_limit_s=0.02)
    t0 = time.perf_counter()
    out = run(cfg, tmp_path / "r", adversaries, executor="process", jobs=1)
    assert time.perf_counter() - t0 < 25
    tim = out.results.timings.set_index("method_key")
    slow = tim.loc["a-slow[c=True,where=solve_batch]"]
    assert slow.status == "timeout" and "solve_batch did not return" in slow.message
    assert tim.loc["a-honest", "status"] == "ok"


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_after_k_consecutive_timeouts_the_rest_is_skipped(adversaries, tmp_path, executor):
    cfg = tiny_config(["a-slow[seconds=30]"], sets=("random",), time_limit_s=0.2, chunk_size=4,
                      limits={"consecutive_timeouts": 2})
    t0 = time.perf_counter()
    out = run(cfg, tmp_path / "r", adversaries, executor=executor, jobs=1)
    assert time.perf_counter() - t0 < 20  # 2 x 0.2 s, not 12 x 0.2 s (or 12 x 30 s)
    sol = out.results.solutions.sort_values("instance")
    assert (sol.status == "timeout").all() and len(sol) == 12
    assert sol.message.iloc[:2].str.contains("interrupted").all()
    assert (sol.message.iloc[2:] == "skipped after 2 consecutive timeouts").all()  # across pieces of work too


def test_the_cut_off_needs_consecutive_timeouts(adversaries, tmp_path):
    cfg = tiny_config(["a-slow[on=random-00003,seconds=30]", "a-slow[on=random-00007,seconds=30]"],
                      sets=("random",), time_limit_s=0.2)
    sol = run(cfg, tmp_path / "r", adversaries).results.solutions
    assert (sol.status == "timeout").sum() == 2 and (sol.status == "solved").sum() == 22


def test_the_cut_off_and_call_limits_are_in_the_configuration():
    cfg = config.from_dict({"prepare_time_limit_s": 5, "limits": {"consecutive_timeouts": 0},
                            "matrix": [{"methods": ["pinv"]}]}, "t")
    assert cfg.prepare_time_limit_s == 5.0 and cfg.limits.consecutive_timeouts == 0
    assert config.from_dict({"matrix": [{"methods": ["pinv"]}]}, "t").limits.consecutive_timeouts == 3


def _children(pid: int) -> set[int]:
    """Every descendant process of ``pid`` (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("phase, methods", [
    ("accuracy", ["a-slow[on=random-00001,seconds=60,c=true]", "a-slow[on=random-00009,seconds=60,c=true]"]),
    ("timing", ["a-slow[where=timing,seconds=60,c=true]"]),
])
def test_no_worker_outlives_a_killed_main_process(adversaries, tmp_path, phase, methods):
    """SIGKILL of the main process while its workers hang in C code (where no signal reaches Python)."""
    out = tmp_path / "r"
    cfg = tmp_path / "slow.toml"
    cfg.write_text('time_limit_s = 30.0\n[timing]\nsample = 4\nrounds = 1\n[[matrix]]\nmethods = ["pinv"]\n')
    args = ["run", "--config", str(cfg), "--sets", "random[size=12]", "--methods", *methods, "--plugin",
            adversaries, "--no-invariance", "--no-report", "--out", str(out), "--jobs", "2"]
    if phase == "accuracy":
        args.append("--no-timing")
    main = subprocess.Popen([sys.executable, "-m", "ldbench.bench.cli", *args], env=env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:
            workers = [p for p in _children(main.pid) if "spawn_main" in _cmdline(p)]
            started = len(workers) >= (2 if phase == "accuracy" else 1) and (
                phase == "accuracy" or bool(list(out.glob("chunks/solutions-*.arrow"))))
            if started:
                break
            time.sleep(0.1)
        assert started, "the workers did not start"
        time.sleep(3.0)  # they are inside the hanging calls now
        workers = _children(main.pid)
        os.kill(main.pid, signal.SIGKILL)
        main.wait()
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.1)
        assert not [p for p in workers if _alive(p)], "orphan worker processes"
    finally:
        if main.poll() is None:
            main.kill()
        for p in _children(main.pid):
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""
