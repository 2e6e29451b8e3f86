"""The accuracy phase's batch path: a method with the capability ``batch`` solves each piece with one
``solve_batch``; its rows are those of per-call solves, bit for bit, on every default set, and a batch that
raises, warns, alters its input or returns an unsolved instance falls back to per-call solves."""

import textwrap
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from ldbench import methods, problems
from ldbench.bench.run import loop
from ldbench.bench.run.config import load_config

PLUGIN = textwrap.dedent('''
    import warnings
    import numpy as np
    from ldbench.methods import BatchSolution, Method, Solution


    class Flaky(Method):
        """pinv per call; its batch misbehaves as ``mode`` says on the instances with an odd index."""
        name = "b-flaky"
        summary = "pinv, with a batch that misbehaves"
        parameters = {"mode": "failed"}
        capabilities = frozenset({"batch"})

        def solve(self, p):
            f = np.linalg.pinv(p.L) @ p.Y
            odd = int(p.name.rsplit("-", 1)[-1]) % 2 if p.name[-1:].isdigit() else 0
            if self.params["mode"] == "failed" and odd:
                return Solution(np.full(12, np.nan), "failed", None, "odd instance, per call", {"iterations": 7})
            return Solution(f, "solved", None, "", {"iterations": 1})

        def solve_batch(self, ps):
            mode = self.params["mode"]
            if mode == "raises":
                raise RuntimeError("no batch today")
            if mode == "warns":
                warnings.warn("a batch warning")
            if mode == "alters" and len(ps):
                ps.problems[0].__dict__["mass"] = 1e3
            f = np.stack([np.linalg.pinv(p.L) @ p.Y for p in ps])
            status = np.full(len(ps), "solved", dtype=object)
            message = np.full(len(ps), "", dtype=object)
            if mode == "failed":
                status[1::2], message[1::2] = "failed", "odd, in the batch (a message per call differs)"
            out = BatchSolution(f, status, None, message)
            out.info["iterations"] = np.ones(len(ps))
            return out
''')

SMALL = {"random": "random[size=300]", "lift": "lift[rate=100]"}


def _batch_methods(config) -> list[str]:
    specs = {m for block in config.matrix for m in block.methods}
    registry = methods.discover()
    return sorted(s for s in specs if "batch" in registry[methods.registry.parse(s)[0]].capabilities
                  and registry[methods.registry.parse(s)[0]].available)


def _rows(tmp_path, config, batch: bool, plugins=()):
    out = loop.run(config, tmp_path / f"run-{batch}", executor="serial", progress=False, batch=batch,
                   plugins=plugins, note=lambda text: None)
    assert out.complete
    sol = out.results.solutions.drop(columns=["method_hash"])
    return sol.sort_values(["set", "method_key", "instance"]).reset_index(drop=True)


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), c  # bit for bit, NaN where NaN
            assert np.array_equal(np.signbit(x), np.signbit(y)), c
        else:
            assert (x.astype(str) == y.astype(str)).all(), c


@pytest.mark.slow
def test_batch_rows_are_the_per_call_rows_on_every_default_set(tmp_path):
    base = load_config("default")
    sets = [SMALL.get(name, name) for name in problems.default_sets()]
    config = base.with_overrides(sets=sets, no_timing=True, no_invariance=True)
    # every default-configuration method string that declares batch, on every set
    config = replace(config, matrix=(replace(config.matrix[0], methods=tuple(_batch_methods(base))),))
    with_batch, per_call = _rows(tmp_path, config, True), _rows(tmp_path, config, False)
    assert set(with_batch.method_key) >= {"s-inverse", "pinv", "s-inverse-qp"}
    assert (with_batch.status != "solved").any()  # unsolved rows exist: the per-call re-solves are exercised
    _same(with_batch, per_call)


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    path = tmp_path_factory.mktemp("plugin") / "flaky.py"  # one file: a method name is registered once
    path.write_text(PLUGIN)
    return path


@pytest.mark.parametrize("mode", ["failed", "raises", "warns", "alters"])
def test_a_batch_that_misbehaves_falls_back_to_per_call_rows(tmp_path, plugin, mode):
    config = load_config("default").with_overrides(sets=["random[size=40]"], methods=[f"b-flaky[mode={mode}]"],
                                                   no_timing=True, no_invariance=True)
    config = replace(config, chunk_size=16)
    with_batch = _rows(tmp_path, config, True, [str(plugin)])
    per_call = _rows(tmp_path, config, False, [str(plugin)])
    _same(with_batch, per_call)
    if mode == "failed":
        odd = with_batch[with_batch.name.str[-1].str.isdigit()]
        assert "odd instance, per call" in set(odd.message)  # the per-call message, not the batch's
        assert set(with_batch.iterations.dropna()) <= {1.0, 7.0}


@pytest.mark.parametrize("runs, marked, want", [
    ([[0], [1], [2], [3]], [1, 3], [[1], [3]]),                   # one run per instance, in order
    ([[1], [0], [2], [3]], [0, 2], [[0], [2]]),                   # one per instance, out of order
    ([[0, 1], [2], [3, 4, 5]], [4], [[3, 4, 5]]),                 # trajectories: the whole run
    ([[0, 1], [2], [3, 4, 5]], [0, 1, 2], [[0, 1], [2]]),
    ([[0], [1], [2]], [], []),
])
def test_the_runs_solved_again_are_those_holding_an_unsolved_instance(runs, marked, want):
    from ldbench.bench.run import batch_checks

    runs = [np.array(r) for r in runs]
    n = sum(len(r) for r in runs)
    mask = np.zeros(n, dtype=bool)
    mask[marked] = True
    got = batch_checks.runs_holding(runs, mask)
    assert [r.tolist() for r in got] == want
