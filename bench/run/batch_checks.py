"""The batch path's checks (``worker.solve_batched``): whether a piece's runs are those ``solve_batch``
makes, whether what it returned keeps the contract, its iterations as per-call rows record them, and which
runs are to be solved again call by call."""

from __future__ import annotations

import numpy as np

from ldbench import problems
from ldbench.methods import BatchSolution


def runs_are_names(pset: problems.ProblemSet, runs: list[np.ndarray]) -> bool:
    """Whether the runs start exactly where an instance's name changes and no name comes back later."""
    names = pset.names
    changes = np.flatnonzero(names[1:] != names[:-1]) + 1
    if isinstance(runs, np.ndarray) and runs.ndim == 2 and runs.shape[1] == 1:  # a piece built from a recipe
        starts = runs[:, 0]
    else:
        starts = np.fromiter((run[0] for run in runs), dtype=np.intp, count=len(runs))
    return (len(starts) == len(changes) + 1 and starts[0] == 0 and np.array_equal(starts[1:], changes)
            and len(set(names.tolist())) == len(starts))


def runs_holding(runs: list[np.ndarray], marked: np.ndarray) -> list[np.ndarray]:
    """The runs (in order) that hold a marked position. Where the piece is one run per instance in order (the
    usual piece of a set without trajectories), those of the marked positions, without a pass over every run."""
    if len(runs) == len(marked):
        at = np.flatnonzero(marked).tolist()
        if all(len(runs[k]) == 1 and runs[k][0] == k for k in at):
            return [runs[k] for k in at]
    return [run for run in runs if marked[run].any()]


def keeps_contract(sol, n: int) -> bool:
    """Whether ``solve_batch`` returned what the contract says for n instances: a ``BatchSolution`` with f
    (n, 12), n statuses and n messages (text), eps None or (n, 6)."""
    if not isinstance(sol, BatchSolution) or not isinstance(sol.f, np.ndarray) or sol.f.shape != (n, 12):
        return False
    if np.shape(sol.status) != (n,) or np.shape(sol.message) != (n,):
        return False
    if not all(type(m) is str for m in set(sol.message.tolist())):
        return False
    return sol.eps is None or np.shape(sol.eps) == (n, 6)


def iterations(info, n: int) -> np.ndarray:
    """A batch's iterations as the per-call rows record them: a number per instance, else NaN."""
    it = info.get("iterations") if isinstance(info, dict) else None
    if isinstance(it, np.ndarray) and it.shape == (n,) and it.dtype.kind in "iuf":
        return it.astype(float)
    if isinstance(it, (int, float, np.integer, np.floating)) and not isinstance(it, bool):
        return np.full(n, float(it))
    return np.full(n, np.nan)
