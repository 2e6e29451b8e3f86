"""A run keeps what methods say to itself: warnings raised in any call (accuracy, invariance, timing) go to
the rows, never to the terminal; kernels are compiled once, in the run's own process, before workers start
(each worker then warms up from the cache before its first piece)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pandas as pd

PLUGIN = textwrap.dedent('''
    import os
    import warnings
    import numpy as np
    from ldbench.methods import Method, Solution

    class Warns(Method):
        name = "t-warns"
        summary = "f = pinv(L) Y, with a warning in every call"

        @staticmethod
        def warm_up():
            with open(os.environ["T_WARM_UP_LOG"], "a") as log:
                log.write(f"{os.getpid()}\\n")

        def prepare(self, p):
            warnings.warn("prepared with care", RuntimeWarning)

        def solve(self, p):
            warnings.warn("Solution may be inaccurate", UserWarning)
            return Solution(np.linalg.pinv(p.L) @ p.Y)
''')


def test_warnings_go_to_the_rows_and_warm_up_runs_once_before_the_workers(tmp_path):
    plugin = tmp_path / "warns.py"
    plugin.write_text(PLUGIN)
    log = tmp_path / "warm-up.log"
    out = tmp_path / "run"
    env = {**os.environ, "T_WARM_UP_LOG": str(log), "PYTHONWARNINGS": "default"}
    proc = subprocess.Popen([sys.executable, "-m", "ldbench.bench.cli", "run", "--sets", "beam", "random[size=8]",
                             "--methods", "t-warns", "--plugin", str(plugin), "--out", str(out), "--jobs", "2",
                             "--no-report", "--no-progress"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert "inaccurate" not in stderr + stdout and "prepared with care" not in stderr + stdout
    sol = pd.read_parquet(out / "solutions.parquet")
    assert sol["message"].str.contains("warnings: UserWarning: Solution may be inaccurate").all()
    inv = pd.read_parquet(out / "invariance.parquet")
    assert inv["note"].str.contains("Solution may be inaccurate").all()
    tim = pd.read_parquet(out / "timings.parquet")
    assert tim["message"].str.contains("prepared with care").all()
    # once in the run's own process (which compiles what is to be compiled, into the cache), then once in
    # each of the two workers, before their first piece (they load what the run's process compiled)
    pids = log.read_text().split()
    assert pids[0] == str(proc.pid) and len(pids) == 3 and len(set(pids)) == 3
    assert json.loads((out / "run.json").read_text())["durations"]["compile_s"] >= 0


def test_min_max_compiles_nothing_after_its_warm_up():
    """Every kernel argument type min-max passes is compiled by its warm-up: a first run on an empty numba
    cache then costs one compilation before the workers start, not a timeout in each worker's first solve
    (a read-only array is another numba type than a writeable one)."""
    script = textwrap.dedent('''
        from ldbench import problems
        from ldbench.methods import _eps_qp as kernels, min_max
        from ldbench.methods.registry import configuration

        min_max.warm_up()
        kinds = {k: len(getattr(kernels, k).signatures) for k in ("solve_box", "solve_arms")}
        for spec in ("min-max", "min-max[weights=length]", "min-max[torque_limits=false]"):
            method = configuration(spec, 0)
            for name in ("random", "dual-panda"):
                for p in list(problems.get_set(name, **({"size": 5} if name == "random" else {"rate": 2})))[:5]:
                    method.solve(p)
        after = {k: len(getattr(kernels, k).signatures) for k in kinds}
        print(kinds == after, kinds, after)
    ''')
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("True"), r.stdout
