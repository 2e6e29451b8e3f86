"""Micro-benchmarks of grading, with pytest-benchmark: ``worker.rows_columns`` (the metric columns and the
labels of one method's rows) on a piece of ``random`` as a worker holds it (made from arrays, unpickled),
for the answers of ``s-inverse``, ``pinv`` and ``s-inverse-qp``.

- ``test_rows_of_a_piece``: the three methods of a fresh piece, one after the other (the parts of grading
  that depend on the instances alone are computed for the first and kept for the others; a worker computes
  them with its grading copy, before the first method, ``worker._grading_copy``);
- ``test_rows_of_one_method``: one method on a piece whose parts are kept already;
- ``test_metric_columns``: ``metrics.evaluate_arrays`` alone on such a piece, with the compiled per-row passes
  (``grade_kernels``) and with numpy's, side by side (the same columns bit for bit).

The time per row is the benchmark's time over ``benchmark.extra_info["rows"]``. Run with
``pytest bench/benchmarks/test_grading.py --benchmark-only``; not collected by the default ``pytest`` run.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from ldbench import methods, problems
from ldbench.bench.grade import metrics
from ldbench.bench.grade import reference as reference_module
from ldbench.bench.run import worker

SIZE = 5000
METHODS = ("s-inverse", "pinv", "s-inverse-qp")


def _c_order(sol: methods.BatchSolution) -> methods.BatchSolution:
    """The answers in C order, as the worker stores a batch's before grading it."""
    return methods.BatchSolution(np.ascontiguousarray(sol.f, dtype=float), np.asarray(sol.status, dtype=object),
                                 sol.eps, sol.message)


@pytest.fixture(scope="module")
def piece():
    blob = pickle.dumps(problems.get_slice("random", 0, SIZE, size=SIZE))
    answers = [(methods.get(k), _c_order(methods.get(k).solve_batch(pickle.loads(blob)))) for k in METHODS]
    reference = metrics.ReferenceArrays.of(reference_module.compute_reference(pickle.loads(blob)))
    return blob, answers, reference


def test_rows_of_a_piece(benchmark, piece) -> None:
    blob, answers, reference = piece
    indices = np.arange(SIZE)

    def grade(pset):
        for method, sol in answers:
            worker.rows_columns(pset, indices, method, "", sol, reference)

    benchmark.extra_info.update(rows=SIZE * len(answers), methods=list(METHODS))
    benchmark.pedantic(grade, setup=lambda: ((pickle.loads(blob),), {}), rounds=7)


def test_rows_of_one_method(benchmark, piece) -> None:
    blob, answers, reference = piece
    pset, (method, sol) = pickle.loads(blob), answers[0]
    worker.rows_columns(pset, np.arange(SIZE), method, "", sol, reference)  # its parts kept
    benchmark.extra_info.update(rows=SIZE, method=method.key)
    benchmark(worker.rows_columns, pset, np.arange(SIZE), method, "", sol, reference)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_metric_columns(benchmark, piece, compiled) -> None:
    blob, answers, reference = piece
    pset, (method, sol) = pickle.loads(blob), answers[2]
    metrics.evaluate_arrays(pset, sol, reference, method, compiled=compiled)  # its parts kept
    benchmark.extra_info.update(rows=SIZE, method=method.key, compiled=compiled)
    benchmark(metrics.evaluate_arrays, pset, sol, reference, method, compiled=compiled)
