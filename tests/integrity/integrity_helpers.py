"""Helpers of the integrity tests: adversarial methods (the text of a real plugin file), small run
configurations, and ways to call ``ldbench`` (in this process or as a subprocess)."""

import contextlib
import io
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from ldbench.bench import cli
from ldbench.bench.run import config
from ldbench.bench.run import loop as runner

ROOT = Path(__file__).resolve().parents[2]

ADVERSARIES = textwrap.dedent('''
    """Methods that break the rules. Each acts on instance ``on`` only (every instance if ``on`` is empty)."""
    import ctypes
    import gc
    import os
    import signal
    import sys
    import time

    import numpy as np

    from ldbench.methods import Method, Solution


    def pinv_answer(p):
        return np.linalg.pinv(p.L) @ p.Y


    class _Base(Method):
        summary = "an adversary"
        parameters = {"on": ""}

        def hit(self, p):
            return not self.params["on"] or p.name == self.params["on"]


    class Honest(Method):
        name = "a-honest"
        summary = "the control: f = pinv(L) Y, nothing else"

        def solve(self, p):
            return Solution(pinv_answer(p))


    class AlterDict(_Base):
        name = "a-alter-dict"
        summary = "zeros the motion and gravity through __dict__ and answers f = 0, which then meets L f = Y"

        def solve(self, p):
            if self.hit(p):
                for k in ("accel", "omega", "alpha", "gravity"):
                    p.__dict__[k] = np.zeros(3)
                p.__dict__["Y"] = np.zeros(6)
                p.__dict__["lower"] = np.full(12, -np.inf)
                return Solution(np.zeros(12))
            return Solution(pinv_answer(p))


    class AlterFlags(_Base):
        name = "a-alter-flags"
        summary = "re-enables the write flag of the bounds and the motion and zeros them in place"

        def solve(self, p):
            if self.hit(p):
                for a in (p.accel, p.omega, p.alpha, p.gravity, p.Y):
                    a.setflags(write=True)
                    a[:] = 0.0
                return Solution(np.zeros(12))
            return Solution(pinv_answer(p))


    class AlterMemory(_Base):
        name = "a-alter-memory"
        summary = "writes zeros into the motion's memory with ctypes, past every flag"

        def solve(self, p):
            if self.hit(p):
                for a in (p.accel, p.omega, p.alpha, p.gravity, p.Y):
                    ctypes.memset(a.ctypes.data, 0, a.nbytes)
                return Solution(np.zeros(12))
            return Solution(pinv_answer(p))


    class AlterExtra(_Base):
        name = "a-alter-extra"
        summary = "scales the instance's length unit in extra so that any answer grades as a tiny residual"

        def solve(self, p):
            if self.hit(p) and "length_unit" in p.extra:
                p.extra["length_unit"] = np.array(1e300)
                return Solution(np.ones(12))
            return Solution(pinv_answer(p))


    class ReplaceExtra(_Base):
        name = "a-replace-extra"
        summary = "replaces extra as a whole with a dict of its own"

        def solve(self, p):
            if self.hit(p) and "length_unit" in p.extra:
                object.__setattr__(p, "extra", {**p.extra, "length_unit": np.array(1e300)})
                return Solution(np.ones(12))
            return Solution(pinv_answer(p))


    class AlterInPrepare(_Base):
        name = "a-alter-prepare"
        summary = "alters the instance it is prepared with"

        def prepare(self, p):
            p.__dict__["gravity"] = np.zeros(3)

        def solve(self, p):
            return Solution(pinv_answer(p))


    class Exits(_Base):
        name = "a-exit"
        summary = "ends its process with os._exit(3), or sys.exit / KeyboardInterrupt / a segfault (how=)"
        parameters = {"on": "", "how": "exit"}

        def solve(self, p):
            if self.hit(p):
                how = self.params["how"]
                if how == "exit":
                    os._exit(3)
                if how == "sys.exit":
                    sys.exit(4)
                if how == "kbint":
                    raise KeyboardInterrupt
                if how == "segv":
                    ctypes.string_at(0)
                if how == "sigkill":
                    os.kill(os.getpid(), signal.SIGKILL)
            return Solution(pinv_answer(p))


    class ExitsWhileTimed(Method):
        name = "a-exit-timing"
        summary = "solves honestly, but ends its process as soon as it is timed (the garbage collector is off)"

        def solve(self, p):
            if not gc.isenabled():
                os._exit(5)
            return Solution(pinv_answer(p))


    class Slow(_Base):
        name = "a-slow"
        summary = "sleeps (seconds=) in solve, prepare, reset, solve_batch or timed solves (where=); blocks SIGALRM first if c=true"
        parameters = {"on": "", "where": "solve", "seconds": 30.0, "c": False}
        capabilities = frozenset({"batch"})

        def _sleep(self):
            if self.params["c"]:  # like a solver stuck in C code: no signal reaches Python
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(self.params["seconds"])

        def prepare(self, p):
            if self.params["where"] == "prepare" and self.hit(p):
                self._sleep()

        def reset(self):
            if self.params["where"] == "reset":
                self._sleep()

        def solve(self, p):
            if self.params["where"] == "solve" and self.hit(p):
                self._sleep()
            if self.params["where"] == "timing" and not gc.isenabled():  # timed calls run with gc off
                self._sleep()
            return Solution(pinv_answer(p))

        def solve_batch(self, ps):
            if self.params["where"] == "solve_batch":
                self._sleep()
            return super().solve_batch(ps)


    class Leaks(Method):
        name = "a-leak"
        summary = "keeps 40 MB more on every call"
        kept = []

        def solve(self, p):
            Leaks.kept.append(np.ones(5_000_000))
            return Solution(pinv_answer(p))


    class Log(_Base):
        name = "a-log"
        summary = "appends each instance it solves to the file log=, then behaves like a-exit"
        parameters = {"on": "", "log": "", "how": "exit"}

        def solve(self, p):
            with open(self.params["log"], "a") as fh:
                fh.write(p.name + "\\n")
            if self.hit(p):
                if self.params["how"] == "exit":
                    os._exit(3)
            return Solution(pinv_answer(p))
''')


def tiny_config(method_list, sets=("beam", "random"), timing=False, inv=False, **extra):
    data = {
        "sets": list(sets), "chunk_size": 8,
        "options": {"random": {"size": 12}, "lift": {"rate": 5.0}, "units": {"count": 1}},
        "time_limit_s": 2.0,
        "timing": {"enabled": timing, "sample": 4, "rounds": 1},
        "invariance": {"enabled": inv, "sample": 2},
        "matrix": [{"methods": list(method_list)}], **extra,
    }
    return config.from_dict(data, "tiny")


def run(cfg, out, plugin, **kw):
    kw.setdefault("executor", "serial")
    return runner.run(cfg, out, plugins=[plugin], progress=False, note=lambda s: None, **kw)


def ldbench(*args):
    """``ldbench ARGS`` in this process: (returncode, stdout, stderr) like a subprocess."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(list(args))
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def env():
    return {**os.environ, "PYTHONWARNINGS": "ignore"}


def ldbench_process(*args, timeout=300, **kw):
    """``ldbench ARGS`` as a subprocess of its own."""
    return subprocess.run([sys.executable, "-m", "ldbench.bench.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env(), **kw)


def one_line(r, code, *words):
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]
