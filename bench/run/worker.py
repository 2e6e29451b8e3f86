"""The worker side of a run: one piece of work solved and graded where it runs (in a worker process, a Dask
worker or the main process).

Non-trajectory instances are solved one by one with ``reset`` before each; trajectory instances in time
order with ``reset`` at each trajectory start. Every call of the method runs under ``guard`` (time limits
for ``prepare``, ``reset`` and ``solve``; anything it raises, ``KeyboardInterrupt`` and ``SystemExit``
included, is that row's ``error`` with the traceback). Python warnings raised by a solve go to its row's
message.

What a method is graded on it never sees: a piece of work arrives as pickled bytes, the method gets its
own unpickled copy, and the rows are graded on another copy unpickled from the same bytes. Every instance
handed to the method is compared with its fingerprint (``fingerprint``) after each call that could change
it; an instance the method altered makes its row ``error`` ("the method altered its input ...").

After ``Limits.consecutive`` consecutive timeouts (or worker deaths) of a method on a set, its remaining
instances there are recorded without being run ("skipped after K consecutive timeouts"); the count goes on
from one piece of work to the next (``Task.streak``).
"""

from __future__ import annotations

import pickle
import time
import warnings
import numpy as np
import pyarrow as pa

from ldbench import methods, problems
from ldbench.bench.grade import invariance, metrics, set_parts
from ldbench.methods import BatchSolution, Method, Solution

from . import arrow_io, batch_checks, results, timing
from .fingerprint import Watch, describe, fingerprint, set_changes, set_fingerprint
from .guard import Guard, Limits, memory_cap
from .plan import DIED, Blob, BoundedCache, Streak, Task, TaskResult, TimingPayload, built_payload

_WORKER_METHODS: dict[tuple[tuple[str, ...], str, int, str], Method] = {}
# grading copies of the pieces a worker had last: at most 16, of at most 20,000 instances together
_GRADING = BoundedCache(16, 20_000, lambda entry: len(entry[0].pset))

# In a worker of the ``process`` executor: the heartbeat the main process's watchdog reads (``guard``).
HEARTBEAT = None

FLUSH_S = 0.5  # a worker of the process executor sends its finished rows at least this often


def _worker_method(plugins: tuple[str, ...], spec: str, index: int, hash_: str = "") -> Method:
    key = (plugins, spec, index, hash_)
    if key not in _WORKER_METHODS:
        for path in plugins:
            methods.load_plugin(path)  # a no-op for a file loaded already
        _WORKER_METHODS[key] = methods.registry.configuration(spec, index)
    return _WORKER_METHODS[key]


class _Prints(dict):
    """Fingerprints of a pristine payload's instances, each taken when first asked for (the batch path of a
    method asks for none unless it falls back to per-call solves)."""

    def __init__(self, pset: problems.ProblemSet) -> None:
        super().__init__()
        self.pset = pset
        self._whole = None
        self.runs_are_names = None  # ``_batchable``'s check of the piece's runs, once known

    def __missing__(self, k: int):
        value = self[k] = fingerprint(self.pset[int(k)])
        return value

    @property
    def whole(self) -> list:
        """The fingerprint of the whole set (what a batch call hands to the method)."""
        if self._whole is None:
            self._whole = set_fingerprint(self.pset)
        return self._whole


def _grading_copy(task: Task, blob: bytes):
    """The payload unpickled for grading alone (no method ever gets a reference to it), with the fingerprints
    of its instances taken (on demand) from it, which nothing else touches, and what grading needs of its
    instances alone computed (``metrics.instance_parts``, the rows' labels) and, where the piece may go
    through the batch path (``task.batch``), that path's checks of the piece (its runs, its fingerprint as a
    set); kept for the other methods of the set. Returns it and the seconds it took (0.0 when it was kept
    already)."""
    key = (task.token, task.payload)
    entry = _GRADING.get(key)
    if entry is not None:
        return entry, 0.0
    metrics.kernels_ready()  # compiled and checked once per process (a Dask worker has no warm-up of its own)
    t0 = time.perf_counter()
    payload = pickle.loads(blob)
    payload.pset.share_derived()
    prints = _Prints(payload.pset)
    if len(task.todo) == len(payload.pset) > 0:  # a resumed piece grades its missing rows alone (pset[todo])
        metrics.instance_parts(payload.pset)
        set_parts.labels(payload.pset)
        if task.batch:  # what the batch path checks of the piece, once for its methods
            prints.runs_are_names = batch_checks.runs_are_names(payload.pset, payload.runs)
            prints.whole  # noqa: B018 - the set's fingerprint, taken now
    entry = _GRADING[key] = payload, prints
    return entry, time.perf_counter() - t0


def _contract(sol) -> tuple[Solution | None, tuple[str, str] | None]:
    if not isinstance(sol, Solution):
        return None, ("error", f"contract: solve returned {type(sol).__name__}, not a Solution")
    if sol.f.shape != (12,):
        return None, ("error", f"contract: solve returned f of shape {sol.f.shape}, not (12,)")
    if sol.eps is not None and sol.eps.shape != (6,):
        sol = Solution(sol.f, sol.status, None, sol.message, sol.info)
    return sol, None


class _Rows:
    """The raw rows of one piece of work (before grading), and the ones not yet sent to the main process."""

    def __init__(self, n: int, report=None) -> None:
        self.f = np.full((n, 12), np.nan)
        self.eps = np.full((n, 6), np.nan)
        self.status = np.full(n, "error", dtype=object)
        self.message = np.full(n, "not solved", dtype=object)
        self.iterations = np.full(n, np.nan)
        self.report = report
        self.unsent: list[int] = []
        self.sent_at = time.monotonic()

    def put(self, i: int, status: str, message: str, f=None, eps=None, iterations=np.nan, send: bool = True) -> None:
        self.status[i], self.message[i], self.iterations[i] = status, message, iterations
        self.f[i] = np.nan if f is None else f
        self.eps[i] = np.nan if eps is None else eps
        if send and self.report is not None:
            self.unsent.append(i)
            if time.monotonic() - self.sent_at > FLUSH_S:
                self.flush()

    def row(self, i: int) -> tuple:
        eps = None if np.isnan(self.eps[i]).all() else self.eps[i].copy()
        return (str(self.status[i]), str(self.message[i]), self.f[i].copy(), eps, float(self.iterations[i]))

    def flush(self) -> None:
        if self.unsent and self.report is not None:
            self.report({i: self.row(i) for i in self.unsent})
        self.unsent = []
        self.sent_at = time.monotonic()

    def batch(self) -> BatchSolution:
        out = BatchSolution(self.f, self.status, self.eps, self.message)
        out.info["iterations"] = self.iterations
        return out


def solve_runs(method: Method, pset: problems.ProblemSet, runs: list[np.ndarray], limits: Limits,
               todo: np.ndarray | None = None, forced: dict | None = None, streak: Streak | None = None,
               g: Guard | None = None, report=None, prints: dict | None = None,
               prepared: bool = False) -> tuple[BatchSolution, Streak]:
    """Every instance of ``runs`` (positions into ``pset``) solved in order with ``reset`` before each run;
    positions not in ``todo`` are skipped (NaN rows); positions in ``forced`` are not solved but recorded as
    given there: ``(status, message, f or None, eps or None, iterations)`` (rows finished by a worker that
    died, or the instance whose solve stopped it). ``report(rows)`` receives finished rows as they come
    (the process executor keeps them if the worker dies). ``prints``: the instances' fingerprints, taken
    from an identical copy no method saw (default: taken here, before the first call). ``prepared``: the
    method's ``prepare`` ran already for this piece."""
    forced = forced or {}
    streak = Streak(streak.kind, streak.count) if streak is not None else Streak()
    g = g or Guard(HEARTBEAT)
    n = len(pset)
    wanted = np.zeros(n, dtype=bool)
    wanted[np.arange(n) if todo is None else np.asarray(todo, dtype=int)] = True
    if getattr(pset, "_derived_rows", False):  # many instances are made: their L, Y, ... from the set's at once
        made = np.flatnonzero(wanted)
        pset.share_derived(compute=True, positions=made)
        if isinstance(prints, _Prints):
            prints.pset.share_derived(compute=True, positions=made)
    rows = _Rows(n, report)
    watch = Watch(pset, [i for i in np.flatnonzero(wanted) if int(i) not in forced], prints)
    altered: set[int] = set()
    current = [-1]
    raised: dict[int, list[str]] = {}

    def keep_warning(msg, category, filename, lineno, file=None, line=None):
        texts = raised.setdefault(current[0], [])
        text = f"{category.__name__}: {msg}"
        if text not in texts:
            texts.append(text)

    def fail_rest(positions: list[int], outcome: tuple[str, str]) -> None:
        for j in positions:
            if j in forced:
                rows.put(j, *forced[j], send=False)
            else:
                rows.put(j, *outcome)
            streak.add(str(rows.status[j]), str(rows.message[j]))

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = keep_warning
        for run in runs:
            run = [int(i) for i in run if wanted[int(i)]]
            ready = False
            for k, i in enumerate(run):
                if i in forced:
                    status, message, f, eps, iterations = forced[i]
                    rows.put(i, status, message, f, eps, iterations, send=False)
                    streak.add(status, message)
                    continue
                skip = streak.skipped(limits.consecutive)
                if skip is not None:
                    rows.put(i, *skip)
                    continue
                if not ready:
                    outcome = None
                    if not prepared:
                        _, outcome, _ = g.call("prepare", limits.prepare_s, method.prepare, pset[i], position=i,
                                               run_end=run[-1] + 1)
                        changed = watch.check(i)
                        if changed:
                            altered.add(i)
                            rows.put(i, "error", describe(changed, "prepare"))
                            streak.add("error", "")
                        prepared = outcome is None
                    if outcome is None:
                        _, outcome, _ = g.call("reset", limits.solve_s, method.reset, position=i, run_end=run[-1] + 1)
                    if outcome is not None:
                        fail_rest([j for j in run[k:] if j not in altered], outcome)
                        break
                    ready = True
                    if i in altered:
                        continue
                current[0] = i
                sol, outcome, _ = g.call("solve", limits.solve_s, method.solve, pset[i], position=i, run_end=i + 1)
                if outcome is None:
                    sol, outcome = _contract(sol)
                changed = watch.check(i)
                if changed:
                    altered.add(i)
                    outcome = ("error", describe(changed, "solve"))
                note = raised.pop(i, None)
                if outcome is not None:
                    message = outcome[1] + (("\nwarnings: " + "; ".join(note)) if note else "")
                    rows.put(i, outcome[0], message)
                else:
                    it = sol.info.get("iterations") if isinstance(sol.info, dict) else None
                    it = float(it) if isinstance(it, (int, float, np.integer, np.floating)) and not isinstance(it, bool) else np.nan
                    message = sol.message
                    if note:
                        message = f"{message}\nwarnings: {'; '.join(note)}" if message else "warnings: " + "; ".join(note)
                    rows.put(i, sol.status, message, sol.f, sol.eps, it)
                streak.add(str(rows.status[i]), str(rows.message[i]))
    # A change found only now was made after the instance's solve, through a reference the method kept.
    for i in watch.prints:
        if i not in altered and rows.status[i] != "error":
            changed = watch.check(i)
            if changed:
                rows.put(i, "error", describe(changed, "a later call (after its own solve)"), send=False)
    rows.flush()
    return rows.batch(), streak


def rows_columns(pset: problems.ProblemSet, indices: np.ndarray, method: Method, hash_: str, sol: BatchSolution,
                 reference: metrics.ReferenceArrays | None) -> dict[str, np.ndarray]:
    """The solutions.parquet rows of one method on ``pset`` (instances ``indices`` of the whole set), as
    columns (numpy arrays, and arrow arrays for the text that repeats or belongs to the set; the timing
    columns are joined at the end of the run)."""
    n = len(pset)

    def same(value: str) -> pa.Array:
        return arrow_io.repeated_text(value, n)

    columns: dict[str, np.ndarray | pa.Array] = {
        "set": same(pset.name), "instance": np.asarray(indices, dtype=np.int64),
        "name": set_parts.labels(pset)[0], "family": set_parts.labels(pset)[1],
        "sweep": np.asarray(pset.sweep, dtype=float), "t": np.asarray(pset.t, dtype=float),
        "method": same(method.name), "params": same(results.params_json(method)),
        "method_key": same(method.key), "method_hash": same(hash_),
        "status": np.asarray(sol.status, dtype=object), "message": np.asarray(sol.message, dtype=object),
    }
    columns.update(metrics.evaluate_arrays(pset, sol, reference, method))
    columns.update({f"f{j}": sol.f[:, j] for j in range(12)})
    eps = sol.eps if sol.eps is not None else np.full((n, 6), np.nan)
    columns.update({f"eps{j}": eps[:, j] for j in range(6)})
    columns["iterations"] = np.asarray(sol.info.get("iterations", np.full(n, np.nan)), dtype=float)
    return columns


def run_task(task: Task, blob: bytes, plugins: tuple[str, ...], limits: Limits, report=None,
             heartbeat=None) -> TaskResult:
    """Execute one piece of work (in a worker or in the main process). ``blob`` is the pickled payload;
    ``report`` and ``heartbeat`` as in ``solve_runs`` and ``guard``."""
    t0 = time.perf_counter()
    if isinstance(blob, Blob):  # the serial executor hands the driver's payload over as it is
        blob = blob.get()
    method = _worker_method(plugins, task.spec, task.index, task.hash)
    if task.kind == "timing":  # timed from a fresh object, as a user's program would start (cold prepare)
        method = methods.registry.configuration(task.spec, task.index)
    with Guard(heartbeat if heartbeat is not None else HEARTBEAT) as g:
        if task.kind == "solve":
            result = _solve_task(task, blob, method, limits, g, report)
        else:
            # Warnings of the invariance and timing calls go to their rows too, never to the terminal.
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if task.kind == "invariance":
                    result = _invariance_task(task, blob, method, limits, g)
                else:
                    result = _timing_task(task, blob, method, limits, g)
            _keep_warnings(result, caught)
    result.seconds = time.perf_counter() - t0
    if task.kind == "solve":  # the piece's seconds: in the method's calls, in the whole task
        result.parts.update(method=g.method_seconds, task=result.seconds)
    result.restart = g.out_of_memory  # memory a method holds on to would cost the next method its rows
    return result


def _keep_warnings(result: TaskResult, caught: list) -> None:
    """The distinct warnings of an invariance or timing job, appended to its rows' note or message."""
    texts = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    if not texts:
        return
    text = "warnings: " + "; ".join(texts[:3]) + (f"; and {len(texts) - 3} more" if len(texts) > 3 else "")
    if result.kind == "invariance":
        result.frame["note"] = [f"{n}; {text}" if n else text for n in result.frame["note"]]
    else:
        row = result.frame["row"]
        row["message"] = f"{row['message']}\n{text}" if row.get("message") else text


def _solve_task(task: Task, blob: bytes, method: Method, limits: Limits, g: Guard, report) -> TaskResult:
    blob, parts = built_payload(task, blob)
    (graded, prints), seconds = _grading_copy(task, blob)
    if seconds:  # once per piece, whatever the number of methods graded on it
        parts["grading_copy"] = seconds
    payload = pickle.loads(blob)  # the method's own copy
    payload.pset.share_derived()
    todo = np.asarray(task.todo)
    with memory_cap(limits.memory_mb):  # the method's calls only: grading below is the harness's business
        found = None
        if task.batch and _batchable(method, task, graded, prints):
            found = solve_batched(method, payload.pset, payload.runs, limits, task.streak, g, prints)
            if found is None:
                payload = pickle.loads(blob)  # per-call solves on a copy the batch call never had
                payload.pset.share_derived()
        if found is None:
            found = solve_runs(method, payload.pset, payload.runs, limits, todo, task.forced, task.streak, g,
                               report, prints)
        sol, streak = found
    pset, ref = graded.pset, graded.reference
    if len(todo) != len(pset):  # a resumed chunk: only the missing rows
        pset, sol = pset[todo], _take(sol, todo)
        if ref is not None:
            ref = ref.take(todo)
    # an arrow table made here, where the pieces run side by side, so that the main process only writes it
    frame = results.table_of(rows_columns(pset, graded.indices[todo], method, task.hash, sol, ref), "solutions")
    return TaskResult(task.kind, frame, task.units, 0.0, streak=streak, parts=parts)


def _batchable(method: Method, task: Task, graded, prints: _Prints) -> bool:
    """Whether a piece may go through ``solve_batch``: the method declares ``batch``, every row of the piece
    is to be solved (none forced or resumed, no streak of timeouts that could skip rows), and the batch's
    runs are the piece's: ``solve_batch`` resets at each change of name (``ProblemSet.trajectories``), the
    per-call path before each run, so a set that repeats a name outside a trajectory (``near-infeasible``,
    ``share``) would be warm-started across instances that per call are solved from a reset."""
    n = len(graded.pset)
    if not ("batch" in getattr(method, "capabilities", ()) and not task.forced and len(task.todo) == n and n > 0
            and task.streak.count == 0):
        return False
    if prints.runs_are_names is None:  # the same for every method of the piece: checked once, on the grading copy
        prints.runs_are_names = batch_checks.runs_are_names(graded.pset, graded.runs)
    return prints.runs_are_names


def solve_batched(method: Method, pset: problems.ProblemSet, runs: list[np.ndarray], limits: Limits,
                  streak: Streak | None, g: Guard, prints: _Prints) -> tuple[BatchSolution, Streak] | None:
    """A piece solved with one ``solve_batch`` (after one ``prepare``, as the per-call path), graded like
    per-call rows: the rows the batch reports ``solved`` are kept, and every run (an instance, or a whole
    trajectory) holding another status is solved again call by call, so that its status, message and
    iterations are those of a per-call solve. None (solve the piece call by call, on a fresh copy) when
    ``prepare`` or the batch raises, times out, warns, breaks the contract or alters its input, or when the
    per-call solves time out (the run of timeouts is counted call by call)."""
    n = len(pset)
    raised: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = lambda msg, category, *a, **k: raised.append(category.__name__)
        first = runs[0]  # prepared on the first instance, its run named as the per-call path names it
        _, outcome, _ = g.call("prepare", limits.prepare_s, method.prepare, pset[int(first[0])],
                               position=int(first[0]), run_end=int(first[-1]) + 1)
        if outcome is not None or raised:
            return None
        sol, outcome, _ = g.call("solve_batch", limits.for_phase("solve_batch", n), method.solve_batch, pset,
                                 position=0, run_end=n)
    if outcome is not None or raised or not batch_checks.keeps_contract(sol, n):
        return None
    if set_changes(prints.whole, pset):
        return None
    # C order, as the per-call rows are stored: the metrics' einsum rounds by memory layout
    f = np.array(sol.f, dtype=float, order="C")
    eps = np.full((n, 6), np.nan) if sol.eps is None else np.array(sol.eps, dtype=float, order="C")
    status = np.asarray(sol.status, dtype=object)
    message = np.asarray(sol.message, dtype=object).copy()
    iterations = batch_checks.iterations(sol.info, n)
    unsolved = status != "solved"
    if unsolved.any():
        again = batch_checks.runs_holding(runs, unsolved)
        todo = np.concatenate(again)
        redo, _ = solve_runs(method, pset, again, limits, todo, streak=Streak(), g=g, prints=prints, prepared=True)
        f[todo], eps[todo], iterations[todo] = redo.f[todo], redo.eps[todo], redo.info["iterations"][todo]
        status = status.copy()
        status[todo], message[todo] = redo.status[todo], redo.message[todo]
    # A timeout (or a death) call by call: the per-call path counts and skips. Otherwise each row ends any
    # streak (``Streak.add``), and a piece goes through the batch only where none was running.
    if (status == "timeout").any() or any(m.startswith(DIED) for m in message[status == "error"].tolist()):
        return None
    streak = Streak()
    out = BatchSolution(f, status, None if np.isnan(eps).all() else eps, message)
    out.info["iterations"] = iterations
    return out, streak


class _Guarded:
    """A method as the invariance checks see it: every call under the guard, every instance a fresh copy,
    and any change the method makes to its copy recorded in ``altered``."""

    def __init__(self, method: Method, g: Guard, limits: Limits) -> None:
        self.method, self.g, self.limits = method, g, limits
        self.name, self.key = method.name, method.key
        self.altered: list[str] = []
        self.broken: tuple[str, str] | None = None

    def reset(self) -> None:
        _, outcome, _ = self.g.call("reset", self.limits.solve_s, self.method.reset)
        self.broken = self.broken or outcome

    def solve(self, p: problems.LoadProblem) -> Solution:
        if self.broken is not None:
            return Solution.failure(*self.broken)
        mine = pickle.loads(pickle.dumps(p, protocol=pickle.HIGHEST_PROTOCOL))
        watch = Watch([mine], [0])
        sol, outcome, _ = self.g.call("solve", self.limits.solve_s, self.method.solve, mine)
        if outcome is None:
            sol, outcome = _contract(sol)
        changed = watch.check(0)
        if changed:
            self.altered.append(f"{p.name or 'instance'}: {', '.join(changed)}")
            return Solution.failure("error", describe(changed, "solve"))
        return sol if outcome is None else Solution.failure(*outcome)


def _invariance_task(task: Task, blob: bytes, method: Method, limits: Limits, g: Guard) -> TaskResult:
    payload = pickle.loads(blob)
    guarded = _Guarded(method, g, limits)
    with memory_cap(limits.memory_mb):
        frame = invariance.check_method(guarded, payload.pset, indices=np.arange(len(payload.pset)),
                                        method_hash=task.hash)
    if guarded.altered:
        note = "the method altered its input (" + "; ".join(guarded.altered[:4]) + "); those solves count as not solved"
        frame["note"] = [f"{n}; {note}" if n else note for n in frame["note"]]
    return TaskResult(task.kind, frame, task.units, 0.0)


def _timing_task(task: Task, blob: bytes, method: Method, limits: Limits, g: Guard) -> TaskResult:
    data: TimingPayload = pickle.loads(blob)
    sample = pickle.loads(data.sample)  # this method's own copies
    runs = [[sample[int(k)] for k in run] for run in data.runs]
    batch_set = None
    if task.timing.batch and "batch" in getattr(method, "capabilities", ()) and data.whole:
        batch_set = pickle.loads(data.whole)
    watched = [Watch(sample.problems, range(len(sample)))]
    if batch_set is not None:
        watched.append(Watch(batch_set.problems, range(len(batch_set))))
    with memory_cap(limits.memory_mb):
        tr = timing.time_runs(method, task.set, runs, data.indices, task.timing.rounds, batch_set, limits, g.beat)
    g.out_of_memory = g.out_of_memory or "MemoryError" in tr.message
    changed = sorted({f for w in watched for k in w.prints for f in w.check(k)})
    if changed:
        tr.status, tr.message = "error", describe(changed, "timing")
        tr.solve_us = tr.solve_us_p95 = tr.solve_us_min = tr.batch_ns = np.nan
        tr.round_ns = np.zeros((0, 0))
    return TaskResult(task.kind, {"row": tr.row(), "samples": tr.samples()}, task.units, 0.0)


def lost_result(task: Task, status: str, message: str) -> TaskResult:
    """The rows of an invariance or timing job that could not finish (its worker died or was stopped)."""
    if task.kind == "invariance":
        frame = invariance.failed_rows(task.set, task.spec, task.key, task.hash, message)
        return TaskResult(task.kind, frame, task.units, 0.0)
    nan = float("nan")
    tr = timing.TimingResult(task.set, task.key, 0, task.timing.rounds, nan, nan, nan, nan, nan, nan,
                             status=status, message=message)
    return TaskResult(task.kind, {"row": tr.row(), "samples": tr.samples()}, task.units, 0.0)


def _take(sol: BatchSolution, idx: np.ndarray) -> BatchSolution:
    out = BatchSolution(sol.f[idx], sol.status[idx], None if sol.eps is None else sol.eps[idx], sol.message[idx])
    out.info = {k: v[idx] for k, v in sol.info.items()}
    return out
