"""A method that ends its process loses no rows but its own instance's, and cannot end the run.

The ``process`` executor: the instance whose solve killed the worker is an ``error`` row saying how the
worker died, the rows before it are kept, the rest of the piece goes to a fresh worker, and the run is
complete (so ``--resume`` has nothing to fail on). In the timing phase only the method's own timing row is
lost. With ``--executor serial`` a crash ends the run, and ``--resume`` goes past it. ``KeyboardInterrupt``
and ``SystemExit`` raised by a method are its rows' errors; the user's Ctrl-C still stops the run."""

import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from integrity_helpers import env, ldbench_process, run, tiny_config

from ldbench.bench.run import results


DEATHS = {  # how the method ends its worker, the instance, what the row says
    "exit": (5, "worker process died (exit code 3) while solving this instance"),
    "segv": (7, "worker process died (signal 11 (SIGSEGV)) while solving this instance"),
    "sigkill": (9, "worker process died (signal 9 (SIGKILL)) while solving this instance"),
}


def test_a_worker_that_dies_keeps_its_rows_and_the_run_goes_on(adversaries, tmp_path):
    crashers = [f"a-exit[on=random-{k:05d},how={how}]" for how, (k, _) in DEATHS.items()]
    out = run(tiny_config([*crashers, "a-honest"], sets=("random",)), tmp_path / "r", adversaries,
              executor="process", jobs=2)
    sol = out.results.solutions
    for how, (k, words) in DEATHS.items():
        crash = sol[sol.method_key.str.contains(f"on=random-{k:05d}", regex=False)].set_index("instance")
        assert crash.loc[k, "status"] == "error" and crash.loc[k, "message"] == words
        assert (crash.drop(index=k).status == "solved").all() and len(crash) == 12
    assert (sol[sol.method_key == "a-honest"].status == "solved").all()
    assert out.complete and out.ok and out.results.run["state"] == "complete"


def test_the_instance_that_killed_its_worker_is_not_solved_again_and_earlier_rows_are_kept(adversaries, tmp_path):
    log = tmp_path / "log.txt"
    cfg = tiny_config([f"a-log[on=random-00006,log={log}]"], sets=("random",), chunk_size=12)
    out = run(cfg, tmp_path / "r", adversaries, executor="process", jobs=1)
    sol = out.results.solutions.set_index("instance")
    assert sol.loc[6, "status"] == "error" and "worker process died (exit code 3)" in sol.loc[6, "message"]
    assert (sol.drop(index=6).status == "solved").all() and len(sol) == 12
    solved = log.read_text().split()
    assert solved.count("random-00006") == 1  # the fresh worker went on past it
    assert all(solved.count(f"random-{k:05d}") in (1, 2) for k in range(12))  # at most the unsent tail twice


def test_a_crash_in_the_timing_phase_costs_only_its_own_timing_row(adversaries, tmp_path):
    cfg = tiny_config(["a-exit-timing", "a-honest"], sets=("beam", "random"), timing=True)
    out = run(cfg, tmp_path / "r", adversaries, executor="process", jobs=2)
    tim = out.results.timings
    dead = tim[tim.method_key == "a-exit-timing"]
    assert (dead.status == "error").all() and len(dead) == 2
    assert dead.message.str.startswith("worker process died (exit code 5) during solve in the timing phase").all()
    assert (tim[tim.method_key == "a-honest"].status == "ok").all()
    assert (out.results.solutions.status == "solved").all()  # its accuracy rows are fine
    assert out.complete and (out.run_dir / "solutions.parquet").is_file()


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_keyboard_interrupt_and_system_exit_of_a_method_are_its_errors(adversaries, tmp_path, executor):
    raising = {"sys.exit": (2, "SystemExit: 4"), "kbint": (4, "raised KeyboardInterrupt")}
    cfg = tiny_config([f"a-exit[on=random-{k:05d},how={how}]" for how, (k, _) in raising.items()],
                      sets=("random",), timing=True, inv=True)
    out = run(cfg, tmp_path / "r", adversaries, executor=executor, jobs=1)
    sol = out.results.solutions
    for how, (k, words) in raising.items():
        rows = sol[sol.method_key.str.contains(f"on=random-{k:05d}", regex=False)].set_index("instance")
        assert rows.loc[k, "status"] == "error" and words in rows.loc[k, "message"]
        assert (rows.drop(index=k).status == "solved").all()
    assert out.complete


SERIAL = textwrap.dedent('''
    import sys
    from ldbench.bench.run import config
    from ldbench.bench.run import loop as runner
    cfg = config.from_dict({{
        "sets": ["random"], "chunk_size": 4, "options": {{"random": {{"size": 12}}}},
        "timing": {{"enabled": False}}, "invariance": {{"enabled": False}},
        "matrix": [{{"methods": [{methods!r}]}}],
    }}, "serial-crash")
    runner.run(cfg, sys.argv[1], resume=len(sys.argv) > 2, executor="serial", plugins=[{plugin!r}], progress=False)
''')


def test_with_the_serial_executor_a_crash_ends_the_run_and_resume_goes_past_it(adversaries, tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SERIAL.format(methods="a-exit[on=random-00006]", plugin=adversaries))
    out = tmp_path / "r"
    first = subprocess.run([sys.executable, str(script), str(out)], env=env(), capture_output=True, text=True)
    assert first.returncode == 3  # the method's own os._exit(3)
    assert json.loads((out / "run.json").read_text())["state"] == "running"
    # the in-flight instance is run once more (an outside kill would be innocent), and dies again ...
    again = subprocess.run([sys.executable, str(script), str(out), "resume"], env=env(), capture_output=True, text=True)
    assert again.returncode == 3 and "it is run again" in again.stderr
    # ... so the next resume records it as error and finishes the run
    done = subprocess.run([sys.executable, str(script), str(out), "resume"], env=env(), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "recorded as error" in done.stderr
    res = results.load(out)
    sol = res.solutions.set_index("instance")
    assert res.complete and len(sol) == 12
    assert sol.loc[6, "status"] == "error" and "ended twice" in sol.loc[6, "message"]
    assert (sol.drop(index=6).status == "solved").all()


def test_the_users_ctrl_c_still_stops_a_serial_run(adversaries, tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "ldbench.bench.cli", "run", "--sets", "random[size=40]",
                             "--methods", "a-slow[seconds=0.2]", "--plugin", adversaries, "--executor", "serial",
                             "--no-timing", "--no-invariance", "--no-report", "--out", str(out)],
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as from a terminal
    deadline = time.time() + 60
    while time.time() < deadline and not (out / "chunks" / ".inflight.json").exists():
        time.sleep(0.05)  # the record of the call in flight: the methods are being solved now
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    assert err.strip().splitlines()[-1].endswith(f"finish the run with: ldbench run --resume --out {out}")
    assert json.loads((out / "run.json").read_text())["state"] == "interrupted"
    # the printed command finishes it: the configuration (sets, methods, plugin, options) comes from run.json
    done = subprocess.run([sys.executable, "-m", "ldbench.bench.cli", "run", "--resume", "--out", str(out),
                           "--executor", "serial", "--no-report"], env=env(), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "run.json").read_text())["state"] == "complete"


def test_an_incomplete_run_exits_3(adversaries, tmp_path):
    # a method whose construction fails in a worker process: its pieces of work fail
    plugin = tmp_path / "fails.py"
    plugin.write_text(textwrap.dedent('''
        import multiprocessing
        import numpy as np
        from ldbench.methods import Method, MethodError, Solution

        class FailsInWorkers(Method):
            name = "a-fails-in-workers"
            summary = "cannot be built in a worker process"

            def check_parameters(self):
                if multiprocessing.parent_process() is not None:
                    raise MethodError("not here")

            def solve(self, p):
                return Solution(np.zeros(12))
    '''))
    r = ldbench_process("run", "--sets", "beam", "--methods", "a-fails-in-workers", "--plugin", plugin,
                        "--no-timing", "--no-invariance", "--no-report", "--out", tmp_path / "r")
    assert r.returncode == 3, r.stderr
    assert "ldbench run --resume --out" in r.stderr
    assert json.loads((tmp_path / "r" / "run.json").read_text())["state"] == "incomplete"
