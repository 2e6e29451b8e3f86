"""Calibrated timing of one method configuration on one problem set (DESIGN section 6).

``time_method(method, pset, sample=256, rounds=5)`` is the whole procedure:

1. a deterministic sample of up to ``sample`` instances: evenly spaced over the set, or, for a trajectory
   set, a contiguous window in the middle of each trajectory (so that warm starts see the set's own time
   step), the windows' sizes proportional to the trajectories' lengths;
2. ``prepare`` on the first sampled instance, untimed by the solve clock, its own time is ``prepare_us``;
   (with time limits, every call runs under ``guard``: ``prepare``, ``reset``, ``solve`` and ``solve_batch``)
3. one warm-up pass over the sample, then ``rounds`` passes with the garbage collector off, each ``solve``
   call timed alone with ``time.perf_counter_ns``; ``reset`` is called outside the timed region before
   every instance of a non-trajectory set and at the start of every trajectory window;
4. per instance the median over rounds; ``solve_us`` is the median over instances, ``solve_us_p95`` the
   95th percentile;
5. ``batch_ns``: the median over ``rounds`` of one ``solve_batch`` call over the whole set divided by its
   size, measured for methods with the capability ``batch`` (for the others ``solve_batch`` is a loop over
   ``solve`` and would only repeat ``solve_us`` at a much higher cost; NaN).

The clock's own overhead (the median of back-to-back ``perf_counter_ns`` pairs) is measured and recorded
as ``timer_ns``; it is *not* subtracted from the reported times (it is tens of nanoseconds, well below the
resolution that matters for a solve).
"""

from __future__ import annotations

import gc
import math
import time
import traceback
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ldbench import problems

from . import guard

DEFAULT_SAMPLE = 256
DEFAULT_ROUNDS = 5


@dataclass
class TimingResult:
    """The timing of one (set, method configuration); times in µs except ``batch_ns`` and ``timer_ns``."""

    set: str
    method_key: str
    sample: int
    rounds: int
    solve_us: float
    solve_us_p95: float
    solve_us_min: float
    prepare_us: float
    batch_ns: float
    timer_ns: float
    status: str = "ok"       # "ok", "error" (a solve raised; message has the traceback), "timeout", "skipped"
    message: str = ""
    indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    per_instance_ns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    round_ns: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (rounds, sample): every timed call

    def samples(self) -> dict[str, np.ndarray]:
        """Every timed call as columns ``instance, round, solve_ns`` (empty unless the status is ok)."""
        rounds, count = self.round_ns.shape
        return {"instance": np.tile(self.indices[:count], rounds).astype(np.int64),
                "round": np.repeat(np.arange(rounds), count).astype(np.int64),
                "solve_ns": self.round_ns.reshape(-1).astype(float)}

    def row(self) -> dict:
        """The scalar fields, as one row of ``timings.parquet``."""
        return {k: getattr(self, k) for k in ("set", "method_key", "sample", "rounds", "solve_us", "solve_us_p95",
                                              "solve_us_min", "prepare_us", "batch_ns", "timer_ns", "status",
                                              "message")}


@contextmanager
def gc_off():
    """The garbage collector disabled for the block (restored as it was). No collection is forced first: a
    full collection of the run's heap costs more than the timed loop of a fast method."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def timer_overhead_ns(pairs: int = 2000) -> float:
    """Median cost of one ``perf_counter_ns`` pair, the floor of every timed call."""
    clock = time.perf_counter_ns
    samples = np.empty(pairs)
    for i in range(pairs):
        t0 = clock()
        t1 = clock()
        samples[i] = t1 - t0
    return float(np.median(samples))


def sample_windows(pset: problems.ProblemSet, sample: int) -> list[np.ndarray]:
    """The sampled instance indices as runs solved in order with ``reset`` before each run.

    Non-trajectory sets: up to ``sample`` evenly spaced instances, each its own run. Trajectory sets: one
    contiguous window per trajectory, centred, sizes proportional to the trajectory lengths.
    """
    if sample < 1:
        raise ValueError(f"sample: {sample!r} breaks the rule sample >= 1")
    n = len(pset)
    if n == 0:
        return []
    if not pset.is_trajectory:
        idx = np.unique(np.linspace(0, n - 1, min(sample, n)).round().astype(int))
        return [np.array([i]) for i in idx]
    runs = []
    for _, idx in pset.trajectories():
        k = max(1, int(round(sample * len(idx) / n)))
        k = min(k, len(idx))
        start = (len(idx) - k) // 2
        runs.append(idx[start:start + k])
    return runs


def time_method(method, pset: problems.ProblemSet, sample: int = DEFAULT_SAMPLE, rounds: int = DEFAULT_ROUNDS,
                batch: bool = True, time_limit: float | None = None) -> TimingResult:
    """Time ``method`` on ``pset`` by the procedure of the module docstring. A call that raises ends the
    measurement with ``status="error"`` and the traceback in ``message`` (times NaN). With ``time_limit``
    (seconds) every call is limited (``prepare`` by ``guard.Limits.prepare_s``, ``solve_batch`` by the limit
    times the set's size): a call that runs longer is interrupted by SIGALRM (armed outside the timed region,
    in the main thread) or classified when it returns, and the measurement ends with ``status="timeout"``."""
    limits = None if time_limit is None else guard.Limits(solve_s=float(time_limit))
    runs = sample_windows(pset, sample)
    instances = [[pset[int(i)] for i in run] for run in runs]
    indices = np.concatenate(runs) if runs else np.zeros(0, dtype=int)
    return time_runs(method, pset.name, instances, indices, rounds, pset if batch else None, limits)


def time_runs(method, set_name: str, runs: list[list[problems.LoadProblem]], indices: np.ndarray, rounds: int,
              batch_set: problems.ProblemSet | None = None, limits: guard.Limits | None = None,
              heartbeat=None) -> TimingResult:
    """``time_method`` on instances chosen already: ``runs`` (lists of instances solved in order with
    ``reset`` before each list; ``indices`` their indices in the set), ``batch_set`` the whole set for
    ``batch_ns`` (None: not measured). ``limits`` None: no time limits; ``heartbeat`` as in ``guard``."""
    if rounds < 1:
        raise ValueError(f"rounds: {rounds!r} breaks the rule rounds >= 1")
    count = len(indices)
    timer = timer_overhead_ns()
    nan = float("nan")
    result = TimingResult(set_name, method.key, count, rounds, nan, nan, nan, nan, nan, timer, indices=indices)
    if count == 0:
        return result
    clock = time.perf_counter_ns
    g = guard.Guard(heartbeat if limits is not None else None)
    if limits is None:
        g.alarm = False
    arm, disarm = (g.arm, g.disarm) if limits is not None else (lambda *a, **k: None, lambda: None)
    solve_limit = limits.solve_s if limits is not None else math.inf
    late = solve_limit * 1e9
    with g:
        try:
            arm("prepare", limits.prepare_s if limits is not None else 0.0)
            t0 = clock()
            method.prepare(runs[0][0])
            result.prepare_us = (clock() - t0) / 1e3
            disarm()
            times = np.empty((rounds, count))
            # The accuracy phase already recorded each solve's warnings in its row; repeating them while timing
            # would only print them again.
            with gc_off(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for r in range(-1, rounds):  # round -1 is the warm-up pass
                    k = 0
                    for run in runs:
                        arm("reset", solve_limit)
                        method.reset()
                        disarm()
                        for p in run:
                            arm("solve", solve_limit, k)
                            t0 = clock()
                            method.solve(p)
                            t1 = clock()
                            disarm()
                            if t1 - t0 > late:
                                raise _Late(t1 - t0)
                            if r >= 0:
                                times[r, k] = t1 - t0
                            k += 1
            per_instance = np.median(times, axis=0)
            result.per_instance_ns = per_instance
            result.round_ns = times
            result.solve_us = float(np.median(per_instance)) / 1e3
            result.solve_us_p95 = float(np.percentile(per_instance, 95)) / 1e3
            result.solve_us_min = float(per_instance.min()) / 1e3
            if batch_set is not None and len(batch_set) and "batch" in getattr(method, "capabilities", ()):
                result.batch_ns = _batch_ns(method, batch_set, rounds, arm, disarm, solve_limit * len(batch_set))
        except (guard.CallTimeout, _Late) as exc:
            disarm()
            seconds = exc.ns / 1e9 if isinstance(exc, _Late) else None
            result.status = "timeout"
            result.message = (f"a timed call took {seconds:.3g} s: over the time limit of {solve_limit:g} s"
                              if seconds is not None else
                              "a timed call ran longer than its time limit and was interrupted")
            result.solve_us = result.solve_us_p95 = result.solve_us_min = result.batch_ns = nan
            result.round_ns = np.zeros((0, 0))
        except KeyboardInterrupt:
            disarm()
            if guard.user_interrupted():
                raise
            result.status, result.message = "error", "KeyboardInterrupt raised by the method:\n" + traceback.format_exc()
        except BaseException:  # noqa: BLE001 - a method that raises is a result, not a crash of the harness
            disarm()
            result.status = "error"
            result.message = traceback.format_exc()
        finally:
            g.call("reset", solve_limit, method.reset)
    if result.status != "ok":
        result.round_ns = np.zeros((0, 0))
    return result


class _Late(Exception):
    """A timed call that returned after its time limit."""

    def __init__(self, ns: int) -> None:
        super().__init__(ns)
        self.ns = ns


def _batch_ns(method, pset: problems.ProblemSet, rounds: int, arm, disarm, limit: float) -> float:
    """Median over rounds of one ``solve_batch`` over the whole set, per instance (ns)."""
    clock = time.perf_counter_ns
    method.reset()
    arm("solve_batch", limit)
    t0 = clock()
    method.solve_batch(pset)  # warm-up (also builds the set's cached stacked arrays)
    t1 = clock()
    disarm()
    if t1 - t0 > limit * 1e9:
        raise _Late(t1 - t0)
    totals = []
    with gc_off():
        for _ in range(rounds):
            method.reset()
            arm("solve_batch", limit)
            t0 = clock()
            method.solve_batch(pset)
            t1 = clock()
            disarm()
            if t1 - t0 > limit * 1e9:
                raise _Late(t1 - t0)
            totals.append(t1 - t0)
    return float(np.median(totals)) / len(pset)
