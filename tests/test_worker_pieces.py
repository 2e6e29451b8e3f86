"""Workers that build their own pieces of a set (``problems.get_slice``) and compute their share of its
reference give the rows of a run whose driver built the set and its reference."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from ldbench import problems
from ldbench.bench.run import loop, plan
from ldbench.bench.run.config import load_config

METHODS = ["s-inverse", "pinv", "s-inverse-qp", "qp-qpsolvers"]


def _config(sets):
    config = load_config("default").with_overrides(sets=sets, methods=METHODS, no_timing=True, no_invariance=True)
    return replace(config, chunk_size=64)


def _rows(out) -> pd.DataFrame:
    assert out.complete
    return out.results.solutions.sort_values(["set", "method_key", "instance"]).reset_index(drop=True)


@pytest.fixture
def sliceable(monkeypatch):
    """``random`` with a ``build_slice`` of its own (the cut of the whole set), so that it qualifies for pieces
    built by workers however its module builds it."""
    module = problems.set_info("random").module
    if getattr(module, "build_slice", None) is None:
        monkeypatch.setattr(module, "build_slice", lambda start, stop, **options: module.build(**options)[start:stop],
                            raising=False)
    return module


def test_pieces_built_by_the_worker_give_the_rows_of_pieces_built_by_the_driver(tmp_path, sliceable):
    config = _config(["random[size=150]", "beam", "lift[rate=20]"])
    built = loop.run(config, tmp_path / "driver", executor="serial", progress=False, note=lambda t: None)
    pieces = loop.run(config, tmp_path / "workers", executor="serial", progress=False, note=lambda t: None,
                      worker_pieces=True)
    kinds = {name: type(s).__name__ for name, s in plan.make_plan(config, with_reference=False,
                                                                   worker_pieces=True).sets.items()}
    assert kinds["random"] == "PieceSet" and kinds["lift"] == "ProblemSet"  # a trajectory set is built whole
    a, b = _rows(built), _rows(pieces)
    pd.testing.assert_frame_equal(a.drop(columns=["method_hash"]), b.drop(columns=["method_hash"]))
    assert (a.ref_gap.notna()).any()  # the reference the workers computed grades the rows


def test_a_piece_set_is_cut_into_index_ranges():
    assert plan.piece_bounds(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert [[int(i) for i in c] for c in (range(a, b) for a, b in plan.piece_bounds(10, 4))] == [
        [0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]


@pytest.mark.slow
def test_dask_local_cluster_gives_the_rows_of_the_serial_executor(tmp_path):
    pytest.importorskip("distributed")
    config = _config(["random[size=150]", "beam"])
    serial = loop.run(config, tmp_path / "serial", executor="serial", progress=False, note=lambda t: None)
    dask = loop.run(config, tmp_path / "dask", executor="dask", jobs=2, progress=False, note=lambda t: None)
    assert dask.results.run["executor"] == "dask"
    pd.testing.assert_frame_equal(_rows(serial), _rows(dask))


EXITING = """
import os
import numpy as np
from ldbench.methods import Method, Solution

class ExitsOnFive(Method):
    name = "exits-on-five"
    summary = "ends its process on instance 5"
    def solve(self, p):
        if p.name == "random-00005":
            os._exit(3)
        return Solution(np.linalg.pinv(p.L) @ p.Y)
"""


@pytest.mark.slow
def test_a_dask_worker_that_dies_costs_only_its_own_piece_of_work(tmp_path, sliceable):
    """Pieces built from recipes travel with their tasks: the worker a method kills takes no other method's
    work with it (scattered payloads were lost with it, and every method's tasks of those pieces)."""
    pytest.importorskip("distributed")
    plugin = tmp_path / "exits.py"
    plugin.write_text(EXITING, encoding="utf-8")
    config = replace(load_config("default").with_overrides(sets=["random[size=48]"], methods=["pinv", "exits-on-five"],
                                                           no_timing=True, no_invariance=True), chunk_size=8)
    assert problems.get_set("random", size=48).names[5] == "random-00005"
    import dask

    # One task at a time per worker: Dask blames a worker's death on every task assigned to it, queued or
    # running, and a task queued behind the killing one could otherwise fail with it by chance.
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        out = loop.run(config, tmp_path / "dask", executor="dask", jobs=2, plugins=[str(plugin)], progress=False,
                       note=lambda t: None)
    rows = out.results.solutions
    pinv = rows[rows.method_key == "pinv"]
    assert sorted(pinv.instance) == list(range(48)) and (pinv.status == "solved").all()
    mine = rows[rows.method_key == "exits-on-five"]
    assert 5 not in set(mine.instance) and len(mine) >= 24  # its piece of instance 5 failed; others ran


def test_a_free_worker_takes_a_piece_of_a_payload_it_had_else_one_no_other_worker_had():
    from collections import deque

    from ldbench.bench.run.executors import _pick, _Worker

    def call(payload):
        return (plan.Task("solve", "s", "m", 0, "m", "h", payload, "t", np.arange(1), 1), None, (), None)

    queue = deque(enumerate([call(0), call(0), call(1), call(1), call(2)]))
    a, b = _Worker(None, None, None), _Worker(None, None, None)
    a.recent.append(0)
    assert _pick(queue, b, [a])[1][0].payload == 1       # payload 0 is a's: b starts payload 1
    b.recent.append(1)
    assert _pick(queue, a, [b])[1][0].payload == 0       # a goes on with its own payload
    assert _pick(queue, b, [a])[1][0].payload == 1
    assert _pick(queue, b, [a])[1][0].payload == 2       # none of b's left: one no other worker had, not a's
    b.recent.append(2)
    assert _pick(queue, b, [a])[1][0].payload == 0       # only a's left: the first queued, rather than idle
    assert not queue


def test_a_bounded_cache_forgets_its_oldest_entries_past_its_count_or_its_budget():
    cache = plan.BoundedCache(3, 10, len)
    for k, value in enumerate(["aaaa", "bbbb", "cc", "dd"]):
        cache[k] = value
    assert list(cache) == [1, 2, 3]          # 16 > 10: the oldest went, then 3 entries hold 8
    cache[4] = "e" * 50
    assert list(cache) == [4]                # the newest is kept even over the budget


def test_a_set_kept_as_columns_is_cut_into_index_arrays_whose_rows_are_its_runs():
    rnd = problems.get_set("random", size=10)
    chunks = plan.chunk_runs(rnd, 4)
    assert [c.shape for c in chunks] == [(4, 1), (4, 1), (2, 1)]
    assert np.concatenate([np.concatenate(c) for c in chunks]).tolist() == list(range(10))


class _Done:
    """A run directory whose solutions hold the rows ``rows`` (set, instance, method_key, method_hash)."""

    def __init__(self, rows):
        self.rows = set(rows)

    def done_keys(self, kind):
        return self.rows if kind == "solutions" else set()


def test_pieces_built_from_recipes_carry_ranges_and_resume_from_the_rows_left(tmp_path, sliceable):
    """The driver holds no array per instance for a set the workers build: a piece is an index range, each
    method's positions still to do a range, the payload a recipe; resumed, a method solves only the rows it
    lacks, and they are the rows of the uninterrupted run."""
    from ldbench.bench.run import worker

    config = replace(_config(["random[size=50]"]), chunk_size=16)
    p = plan.make_plan(config, with_reference=False, worker_pieces=True)
    assert isinstance(p.sets["random"], plan.PieceSet)
    pinv = next(pm for pm in p.methods_of("random") if pm.key == "pinv")
    done = _Done(("random", i, pinv.key, pinv.hash) for i in [*range(10), 20])
    calls, _, _, blobs = plan.pending_work(p, done, "token")
    tasks = [t for t, _ in calls]
    assert {type(t.instances) for t in tasks} == {range}
    assert all(len(blobs[t.payload]) < 2000 for t in tasks)  # a recipe, not 16 instances
    others = [t for t in tasks if t.key != "pinv"]
    assert all(t.todo == range(len(t.instances)) for t in others)
    mine = [t for t in tasks if t.key == "pinv"]
    assert [np.asarray(t.instances)[np.asarray(t.todo)].tolist() for t in mine[:2]] == [
        list(range(10, 16)), [*range(16, 20), *range(21, 32)]]
    assert all(t.todo == range(len(t.instances)) for t in mine[2:])  # nothing done there: still a range
    full = loop.run(config, tmp_path / "full", executor="serial", progress=False, note=lambda t: None)
    rows = full.results.solutions.set_index(["method_key", "instance"]).sort_index()
    limits = loop._limits(config)
    for t in mine:
        frame = worker.run_task(t, blobs[t.payload], (), limits).frame
        got = frame.to_pandas() if hasattr(frame, "to_pandas") else frame
        want = np.asarray(t.instances)[np.asarray(t.todo)]
        assert got["instance"].tolist() == want.tolist()
        expected = rows.loc[[("pinv", int(i)) for i in want]]
        np.testing.assert_array_equal(got[[f"f{k}" for k in range(12)]].to_numpy(),
                                      expected[[f"f{k}" for k in range(12)]].to_numpy())
        np.testing.assert_array_equal(got["ref_gap"].to_numpy(), expected["ref_gap"].to_numpy())
