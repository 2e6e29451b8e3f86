"""What grading needs of a set's instances alone, computed once per set and shared by the methods graded on it.

Every method of a piece of work is graded on the same set object (the worker keeps the piece it unpickled for
grading), and much of ``metrics.evaluate_arrays`` does not depend on the answers: the grasp geometry of the
non-squeezing decomposition, the virtual-link frames, the bound masks and tolerances. ``part(pset, name,
make)`` computes such a part with ``make()`` on first use and keeps it for the ``KEEP`` sets graded last, so the
numbers are the very arrays a fresh computation gives (read-only, so that no caller can change them for the
next). Sets are immutable, so a part cannot go stale; a set's id is checked against a weak reference, so a new
set that reuses the id of a freed one starts afresh.

``stacked(pset)`` and the helpers below give per-instance facts in stacked form without making an instance
view of a set made from arrays (``ProblemSet.from_arrays``); a set made from instances is read as before.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from typing import Any, Callable

import numpy as np
import pyarrow as pa

from ldbench import problems

KEEP = 4  # sets whose parts are kept: a piece, its SI copy (the `units` set) and the next piece's
KEEP_BYTES = 256 * 2**20  # and no more than this in all, but for the set graded last (about 2 KB an instance)

_CACHE: "OrderedDict[int, tuple[weakref.ref, dict]]" = OrderedDict()
_LOCK = threading.Lock()  # a Dask worker grades in threads


def parts(pset: problems.ProblemSet) -> dict:
    """The parts kept for ``pset`` (a dict, empty on first use)."""
    key = id(pset)
    with _LOCK:
        entry = _CACHE.get(key)
        if entry is not None and entry[0]() is pset:
            _CACHE.move_to_end(key)
            return entry[1]
        kept: dict = {}
        _CACHE[key] = (weakref.ref(pset), kept)
        while len(_CACHE) > KEEP or (len(_CACHE) > 1 and sum(_nbytes(e[1]) for e in _CACHE.values()) > KEEP_BYTES):
            _CACHE.popitem(last=False)
        return kept


def _nbytes(value) -> int:
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (tuple, list)):
        return sum(_nbytes(v) for v in value)
    if isinstance(value, dict):
        return sum(_nbytes(v) for v in value.values())
    return int(getattr(value, "nbytes", 0))  # an arrow array, the factors of ``grade_kernels.Factored``


def _read_only(value):
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, tuple):
        for v in value:
            _read_only(v)
    return value


def part(pset: problems.ProblemSet, name: str, make: Callable[[], Any]) -> Any:
    """``make()`` for ``pset``, computed on first use (arrays, or tuples of them, made read-only)."""
    kept = parts(pset)
    if name not in kept:
        kept[name] = _read_only(make())
    return kept[name]


def clear() -> None:
    """Forget every kept part."""
    with _LOCK:
        _CACHE.clear()


def labels(pset: problems.ProblemSet) -> tuple[pa.Array, pa.Array]:
    """The names and families of the instances as arrow text arrays (the rows' text columns), kept per set."""
    return part(pset, "labels", lambda: (pa.array(pset.names.astype(object), type=pa.string()),
                                         pa.array(pset.families.astype(object), type=pa.string())))


def arm_groups(pset: problems.ProblemSet) -> tuple[tuple[np.ndarray, tuple[int, int] | None], ...]:
    """Instances grouped by the shape of their arms (None: no arms); one group in every built-in set."""
    n = len(pset)
    if pset.columns is not None:  # one shape for every row
        return ((np.arange(n), pset.arm_dofs[0] if n else None),)
    groups: dict[Any, list[int]] = {}
    for i, d in enumerate(None if p.arms is None else p.arms.dofs for p in pset):
        groups.setdefault(d, []).append(i)
    return tuple((np.asarray(idx), d) for d, idx in groups.items())


def limited_joints(pset: problems.ProblemSet) -> np.ndarray:
    """(n,) bool: the instance has arms with a finite joint-torque limit (``LoadProblem.has_torque_limits``)."""
    n = len(pset)
    if pset.columns is not None:
        if not pset.has_arms:
            return np.zeros(n, dtype=bool)
        return np.isfinite(pset.arm_array("tau_max1")).any(axis=1) | np.isfinite(pset.arm_array("tau_max2")).any(axis=1)
    if any(p.arms is not None for p in pset):
        return np.array([p.has_torque_limits for p in pset])
    return np.zeros(n, dtype=bool)


def extra_first(pset: problems.ProblemSet, key: str, default: float) -> np.ndarray:
    """(n,) float: the first element of each instance's ``extra[key]``, ``default`` where it has none."""
    n = len(pset)
    if pset.columns is not None:
        extra = pset.columns["extra"]
        if key not in extra:
            return np.full(n, default)
        return np.asarray(extra[key]).reshape(n, -1)[:, 0].astype(float)
    return np.array([float(p.extra[key].reshape(-1)[0]) if key in p.extra else default for p in pset])
