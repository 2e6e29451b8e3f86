"""The run matrix: sets x method configurations, solved, graded, timed and written (DESIGN sections 5-7).

A run has four phases:

1. **plan**: build every set once, expand the configuration's method strings per set (a family whose
   ``requires`` are missing is skipped with a note), fetch each set's reference optimum
   (``bench.reference.get_reference``, cached on disk by that module);
2. **accuracy**: pieces of work of up to ``chunk_size`` instances x one method configuration (a trajectory
   is never split), solved by an executor (``serial``, ``process`` or ``dask``). Each piece ships its
   instances (pickled once, shared by every method of the set) and its slice of the reference, so workers
   neither rebuild sets nor recompute references. Non-trajectory instances are solved one by one with
   ``reset`` before each; trajectory instances in time order with ``reset`` at each trajectory start.
   A solve that raises becomes a row with status ``error`` and the traceback as its message; a solve that
   takes longer than ``time_limit_s`` becomes ``timeout``. Three layers enforce the limit: a solve that
   returns late is classified after it returns (every executor); Python code is interrupted by
   ``SIGALRM`` where the solve runs in a process's main thread (``serial``, ``process``); and the
   ``process`` executor's watchdog stops a worker whose solve has not returned ``time_limit_s + grace``
   seconds after it started (a hang in C code, which no signal interrupts), records that instance as
   ``timeout`` and gives the rest of the piece of work to a fresh worker. The invariance checks run on the
   same executor;
3. **timing**: always serial, in the main process, after the executor has shut down (``bench.timing``);
4. **combine**: the chunks become ``solutions.parquet``, ``timings.parquet`` and ``invariance.parquet``,
   the timing columns are joined onto the solutions, and a summary is returned.

``run(config, ...)`` is the entry point; ``ldbench run`` is a thin layer over it.
"""

from __future__ import annotations

import importlib.util
import math
import os
import pickle
import signal
import sys
import threading
import time
import traceback
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
import pandas as pd

import methods
import problems
from methods import BatchSolution, Method, MethodError, Solution

from . import ConfigError, invariance, metrics, results, timing
from .config import RunConfig

EXECUTORS = ("serial", "process", "dask")
DEFAULT_EXECUTOR = "process"


# --- the plan ------------------------------------------------------------------------------------------------

@dataclass
class PlannedMethod:
    """One method configuration on one set. ``spec``/``index`` rebuild it anywhere: ``expand(spec)[index]``."""

    set: str
    spec: str
    index: int
    method: Method
    hash: str

    @property
    def key(self) -> str:
        return self.method.key


@dataclass
class Plan:
    config: RunConfig
    sets: dict[str, problems.ProblemSet]
    methods: list[PlannedMethod]
    references: dict[str, Any]
    plugins: tuple[str, ...] = ()
    notes: list[str] = field(default_factory=list)

    def methods_of(self, set_name: str) -> list[PlannedMethod]:
        return [m for m in self.methods if m.set == set_name]

    @property
    def current_hashes(self) -> dict[tuple[str, str], str]:
        return {(m.set, m.key): m.hash for m in self.methods}

    @property
    def order(self) -> list[tuple[str, str]]:
        return [(m.set, m.key) for m in self.methods]

    def records(self) -> list[dict[str, Any]]:
        return [{"set": m.set, "spec": m.spec, "index": m.index, **results.method_record(m.method, m.hash)}
                for m in self.methods]


def _family(spec: str) -> str:
    return methods.registry.parse(spec)[0]


def make_plan(config: RunConfig, plugins: Iterable[str] = (), *, with_reference: bool = True,
              note: Callable[[str], None] | None = None, timer: dict | None = None) -> Plan:
    """Resolve ``config`` into sets and configured methods (``MethodError`` / ``ConfigError`` on bad names)."""
    plugins = tuple(str(Path(p).expanduser().resolve()) for p in plugins)
    registry = methods.discover(plugins)
    notes: list[str] = []
    say = note or (lambda text: None)
    expanded: dict[str, list[Method]] = {}
    skipped: set[str] = set()
    planned: list[PlannedMethod] = []
    hashes: dict[int, str] = {}
    for spec in config.sets:
        seen: set[str] = set()
        for text in config.methods_for(spec.name):
            family = _family(text)
            entry = registry.get(family)
            if entry is None:
                known = ", ".join(sorted(registry)) or "none"
                raise MethodError(f"method {family!r} (in {text!r}) is unknown; the known methods are: {known}")
            if not entry.available:
                if family not in skipped:
                    skipped.add(family)
                    notes.append(f"method {family!r} skipped: {entry.reason}")
                    say(notes[-1])
                continue
            if text not in expanded:
                expanded[text] = methods.expand(text)
            for index, method in enumerate(expanded[text]):
                if method.key in seen:
                    continue
                seen.add(method.key)
                if id(method) not in hashes:
                    hashes[id(method)] = results.method_hash(method)
                planned.append(PlannedMethod(spec.name, text, index, method, hashes[id(method)]))
    # Sets are built once the method strings are known to be good (a typo should not cost the build).
    t0 = time.perf_counter()
    sets = {spec.name: problems.get_set(spec.name, **spec.options) for spec in config.sets}
    if timer is not None:
        timer["build_sets_s"] = time.perf_counter() - t0
    references: dict[str, Any] = {}
    if with_reference:
        t0 = time.perf_counter()
        get_reference = _reference_function()
        if get_reference is None:
            notes.append("bench.reference is not available: the ref_* columns are NaN")
            say(notes[-1])
        else:
            for name in sets:
                if any(m.set == name for m in planned):
                    references[name] = get_reference(sets[name])
        if timer is not None:
            timer["reference_s"] = time.perf_counter() - t0
    return Plan(config, sets, planned, references, plugins, notes)


def _reference_function():
    if importlib.util.find_spec("bench.reference") is None:
        return None
    from . import reference
    return reference.get_reference


# --- pieces of work -----------------------------------------------------------------------------------------

def chunk_runs(pset: problems.ProblemSet, chunk_size: int) -> list[list[np.ndarray]]:
    """The set cut into chunks of runs (index arrays solved in order with ``reset`` before each run):
    every instance its own run, or for a trajectory set every trajectory; a chunk holds whole runs, up to
    ``chunk_size`` instances (a longer trajectory is one chunk by itself)."""
    if pset.is_trajectory:
        runs = [idx for _, idx in pset.trajectories()]
    else:
        runs = [np.array([i]) for i in range(len(pset))]
    chunks: list[list[np.ndarray]] = []
    current: list[np.ndarray] = []
    size = 0
    for run in runs:
        if current and size + len(run) > chunk_size:
            chunks.append(current)
            current, size = [], 0
        current.append(run)
        size += len(run)
    if current:
        chunks.append(current)
    return chunks


@dataclass
class Payload:
    """What a worker needs for one chunk of a set, pickled once and shared by every method of the set."""

    pset: problems.ProblemSet        # the chunk's instances (positions 0..k-1)
    indices: np.ndarray              # their indices in the whole set
    runs: list[np.ndarray]           # runs as positions into ``pset``
    reference: metrics.ReferenceArrays | None


@dataclass
class Task:
    kind: str            # "solve" or "invariance"
    set: str
    spec: str
    index: int
    key: str
    hash: str
    payload: int         # id of the payload blob
    token: str           # identifies the run, so a worker caches a payload blob once per run
    todo: np.ndarray     # positions of the payload still to do (solve), or all (invariance)
    units: int
    forced: dict[int, str] = field(default_factory=dict)  # position -> timeout message (see solve_runs)


@dataclass
class TaskResult:
    kind: str
    frame: pd.DataFrame | dict[str, np.ndarray]  # solution columns, or the invariance rows
    units: int
    seconds: float


# --- worker side ---------------------------------------------------------------------------------------------

_WORKER_METHODS: dict[tuple[tuple[str, ...], str, int, str], Method] = {}
_WORKER_PAYLOADS: dict[tuple[str, int], Payload] = {}


class _SolveTimeout(BaseException):
    """Raised by SIGALRM inside a solve (a BaseException, so that a method's ``except Exception`` lets it pass)."""


def _on_alarm(signum, frame):  # pragma: no cover - timing dependent
    raise _SolveTimeout()


def _alarm_available() -> bool:
    return threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")


def _worker_method(plugins: tuple[str, ...], spec: str, index: int, hash_: str = "") -> Method:
    key = (plugins, spec, index, hash_)
    if key not in _WORKER_METHODS:
        for path in plugins:
            methods.load_plugin(path)  # a no-op for a file loaded already
        _WORKER_METHODS[key] = methods.expand(spec)[index]
    return _WORKER_METHODS[key]


def _payload(task: "Task", blob: bytes | Payload) -> Payload:
    """The payload (unpickled where it came as bytes); cached, since the same chunk is sent with every
    method of its set."""
    if isinstance(blob, Payload):
        return blob
    key = (task.token, task.payload)
    payload = _WORKER_PAYLOADS.get(key)
    if payload is None:
        payload = pickle.loads(blob)
        if len(_WORKER_PAYLOADS) >= 32:
            _WORKER_PAYLOADS.pop(next(iter(_WORKER_PAYLOADS)))
        _WORKER_PAYLOADS[key] = payload
    return payload


# In a worker of the ``process`` executor: shared memory [position, start time (time.monotonic), 0 = idle]
# that the main process watches, to stop a worker whose solve does not return (e.g. a hang in C code).
_HEARTBEAT = None


def solve_one(method: Method, p: problems.LoadProblem, time_limit: float, alarm: bool,
              position: int = -1) -> tuple[Solution, float]:
    """One solve under the harness's rules: (Solution, seconds). Never raises for a method's fault."""
    beat = _HEARTBEAT
    t0 = time.perf_counter()
    try:
        try:
            if alarm:
                signal.setitimer(signal.ITIMER_REAL, time_limit)
            if beat is not None:
                beat[0] = position
                beat[1] = time.monotonic()
            sol = method.solve(p)
        finally:
            if beat is not None:
                beat[1] = 0.0
            if alarm:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
    except _SolveTimeout:
        seconds = time.perf_counter() - t0
        return Solution.failure("timeout", f"solve interrupted after {seconds:.3g} s: over the time limit of "
                                           f"{time_limit:g} s"), seconds
    except Exception:  # noqa: BLE001 - a method that raises is a row, not the end of the run
        return Solution.failure("error", traceback.format_exc()), time.perf_counter() - t0
    seconds = time.perf_counter() - t0
    if seconds > time_limit:
        return Solution.failure("timeout", f"solve took {seconds:.3g} s: over the time limit of {time_limit:g} s"), seconds
    if not isinstance(sol, Solution):
        return Solution.failure("error", f"contract: solve returned {type(sol).__name__}, not a Solution"), seconds
    if sol.f.shape != (12,):
        return Solution.failure("error", f"contract: solve returned f of shape {sol.f.shape}, not (12,)"), seconds
    if sol.eps is not None and sol.eps.shape != (6,):
        sol = Solution(sol.f, sol.status, None, sol.message, sol.info)
    return sol, seconds


def solve_runs(method: Method, pset: problems.ProblemSet, runs: list[np.ndarray], time_limit: float,
               todo: np.ndarray | None = None, forced: dict[int, str] | None = None) -> BatchSolution:
    """Every instance of ``runs`` (positions into ``pset``) solved in order with ``reset`` before each run;
    positions not in ``todo`` are skipped (NaN rows); positions in ``forced`` are not solved but recorded
    as ``timeout`` with the given message (a solve there stopped a worker before)."""
    forced = forced or {}
    n = len(pset)
    f = np.full((n, 12), np.nan)
    eps = np.full((n, 6), np.nan)
    status = np.full(n, "error", dtype=object)
    message = np.full(n, "not solved", dtype=object)
    iterations = np.full(n, np.nan)
    wanted = np.ones(n, dtype=bool) if todo is None else np.isin(np.arange(n), todo)
    alarm = _alarm_available()
    previous = signal.signal(signal.SIGALRM, _on_alarm) if alarm else None
    # Python warnings raised by a solve go to its row's message instead of the terminal.
    current = [-1]
    raised: dict[int, list[str]] = {}

    def keep_warning(msg, category, filename, lineno, file=None, line=None):
        texts = raised.setdefault(current[0], [])
        text = f"{category.__name__}: {msg}"
        if text not in texts:
            texts.append(text)

    caught = warnings.catch_warnings()
    caught.__enter__()
    warnings.simplefilter("always")
    warnings.showwarning = keep_warning
    try:
        prepared = False
        for run in runs:
            run = [int(i) for i in run if wanted[int(i)]]
            if not run:
                continue
            try:
                if not prepared:
                    method.prepare(pset[run[0]])
                    prepared = True
                method.reset()
            except Exception:  # noqa: BLE001
                tb = traceback.format_exc()
                status[run] = "error"
                message[run] = tb
                continue
            for i in run:
                if i in forced:
                    status[i], message[i] = "timeout", forced[i]
                    continue
                current[0] = i
                sol, _ = solve_one(method, pset[i], time_limit, alarm, i)
                f[i] = sol.f
                status[i] = sol.status
                message[i] = sol.message
                if sol.eps is not None:
                    eps[i] = sol.eps
                it = sol.info.get("iterations") if isinstance(sol.info, dict) else None
                if isinstance(it, (int, float, np.integer, np.floating)) and not isinstance(it, bool):
                    iterations[i] = float(it)
    finally:
        caught.__exit__(None, None, None)
        if alarm:
            signal.signal(signal.SIGALRM, previous)
    for i, texts in raised.items():
        if i >= 0:
            note = "warnings: " + "; ".join(texts)
            message[i] = f"{message[i]}\n{note}" if message[i] else note
    out = BatchSolution(f, status, eps, message)
    out.info["iterations"] = iterations
    return out


def rows_columns(pset: problems.ProblemSet, indices: np.ndarray, method: Method, hash_: str, sol: BatchSolution,
                 reference: metrics.ReferenceArrays | None) -> dict[str, np.ndarray]:
    """The solutions.parquet rows of one method on ``pset`` (instances ``indices`` of the whole set), as
    columns (numpy arrays; the timing columns are joined at the end of the run)."""
    n = len(pset)

    def same(value) -> np.ndarray:
        out = np.empty(n, dtype=object)
        out[:] = value
        return out

    columns: dict[str, np.ndarray] = {
        "set": same(pset.name), "instance": np.asarray(indices, dtype=np.int64),
        "name": pset.names.astype(object), "family": pset.families.astype(object),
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


def run_task(task: Task, blob: bytes | Payload, plugins: tuple[str, ...], time_limit: float) -> TaskResult:
    """Execute one piece of work (in a worker or in the main process)."""
    t0 = time.perf_counter()
    payload = _payload(task, blob)
    method = _worker_method(plugins, task.spec, task.index, task.hash)
    if task.kind == "solve":
        todo = np.asarray(task.todo)
        sol = solve_runs(method, payload.pset, payload.runs, time_limit, todo, task.forced)
        pset, ref = payload.pset, payload.reference
        if len(todo) != len(pset):  # a resumed chunk: only the missing rows
            pset, sol = pset[todo], _take(sol, todo)
            if ref is not None:
                ref = metrics.ReferenceArrays(ref.verdict[todo], ref.f[todo], ref.cost[todo])
        frame = rows_columns(pset, payload.indices[todo], method, task.hash, sol, ref)
    else:
        alarm = _alarm_available()
        previous = signal.signal(signal.SIGALRM, _on_alarm) if alarm else None
        try:
            frame = invariance.check_method(method, payload.pset, indices=np.arange(len(payload.pset)),
                                            method_hash=task.hash,
                                            solve=lambda m, p: solve_one(m, p, time_limit, alarm)[0])
        finally:
            if alarm:
                signal.signal(signal.SIGALRM, previous)
    return TaskResult(task.kind, frame, task.units, time.perf_counter() - t0)


def _take(sol: BatchSolution, idx: np.ndarray) -> BatchSolution:
    out = BatchSolution(sol.f[idx], sol.status[idx], None if sol.eps is None else sol.eps[idx], sol.message[idx])
    out.info = {k: v[idx] for k, v in sol.info.items()}
    return out


# --- executors ------------------------------------------------------------------------------------------------

class _Serial:
    """Runs each task in the main process when its result is asked for."""

    name = "serial"

    def __init__(self, jobs: int | None = None) -> None:
        self.workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def put(self, payload: Payload):
        return payload

    def map(self, calls: list[tuple]) -> Iterator[tuple[int, Any, BaseException | None]]:
        for i, args in enumerate(calls):
            yield i, run_task(*args), None


def _worker_init() -> None:
    # Workers share the cores with each other: one BLAS thread each (the matrices are 6 x 12 anyway).
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _pool_worker(conn, beat) -> None:
    """The loop of one ``process`` worker: receive (i, call), answer ("ok", TaskResult) or ("error", exc)."""
    global _HEARTBEAT
    _worker_init()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's business
    _HEARTBEAT = beat
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        i, (task, blob, plugins, limit) = message
        try:
            answer = ("ok", run_task(task, blob, plugins, limit))
        except BaseException as exc:  # noqa: BLE001 - reported to the main process
            answer = ("error", _portable(exc))
        try:
            conn.send((i, answer))
        except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
            conn.send((i, ("error", RuntimeError(f"result cannot be sent back: {type(exc).__name__}: {exc}"))))


def _portable(exc: BaseException) -> BaseException:
    try:
        pickle.dumps(exc)
        return exc
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{type(exc).__name__}: {exc}")


@dataclass
class _Worker:
    process: Any
    conn: Any
    beat: Any
    busy: tuple | None = None  # (i, call) in progress


class _Process:
    """A pool of worker processes over the machine's cores (``spawn``: nothing inherited from the main
    process's threads), with a watchdog: a solve still running ``time_limit + grace`` seconds after it
    started (a hang in C code, which no signal interrupts) stops its worker; the instance is recorded as
    ``timeout`` and the rest of its piece of work is given to a fresh worker."""

    name = "process"

    def __init__(self, jobs: int | None = None, time_limit: float = 10.0) -> None:
        import multiprocessing

        self.ctx = multiprocessing.get_context("spawn")
        self.workers = jobs or os.cpu_count() or 1
        self.time_limit = time_limit
        self.grace = max(1.0, time_limit)
        self.pool: list[_Worker] = []
        self.stopped = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        for w in self.pool:
            try:
                w.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        deadline = time.monotonic() + 5.0
        for w in self.pool:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
        self.pool = []

    def _start(self) -> _Worker:
        parent, child = self.ctx.Pipe()
        beat = self.ctx.Array("d", 2, lock=False)
        process = self.ctx.Process(target=_pool_worker, args=(child, beat), daemon=True, name="ldbench-worker")
        process.start()
        child.close()
        return _Worker(process, parent, beat)

    def _replace(self, w: _Worker) -> None:
        w.process.kill()
        w.process.join()
        w.conn.close()
        self.pool[self.pool.index(w)] = self._start()

    def put(self, payload: Payload) -> bytes:
        # Pickled once here; each worker unpickles a chunk once and keeps it for the set's other methods.
        return pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)

    def map(self, calls: list[tuple]):
        from collections import deque
        from multiprocessing.connection import wait as wait_for

        queue = deque(enumerate(calls))
        self.pool = [self._start() for _ in range(min(self.workers, len(calls)))]
        while queue or any(w.busy for w in self.pool):
            for w in self.pool:
                if w.busy is None and queue:
                    w.busy = queue.popleft()
                    w.conn.send(w.busy)
            busy = [w for w in self.pool if w.busy]
            ready = wait_for([w.conn for w in busy], timeout=0.2)
            for w in busy:
                if w.conn not in ready:
                    continue
                i, call = w.busy
                try:
                    _, (state, value) = w.conn.recv()
                except (EOFError, OSError):
                    code = w.process.exitcode
                    w.busy = None
                    self._replace(w)
                    yield i, None, RuntimeError(f"worker process died (exit code {code}) in {call[0].kind} "
                                                f"{call[0].set} {call[0].key}")
                    continue
                w.busy = None
                yield (i, value, None) if state == "ok" else (i, None, value)
            now = time.monotonic()
            for w in self.pool:
                started = w.beat[1]
                if w.busy is None or started <= 0 or now - started <= self.time_limit + self.grace:
                    continue
                i, call = w.busy
                task, position = call[0], int(w.beat[0])
                w.busy = None
                self._replace(w)
                self.stopped += 1
                note = (f"solve did not return within {self.time_limit + self.grace:g} s (time limit "
                        f"{self.time_limit:g} s); its worker process was stopped")
                if task.kind == "solve":
                    retry = replace(task, forced={**task.forced, position: note})
                    queue.appendleft((i, (retry, *call[1:])))
                else:
                    yield i, TaskResult("invariance", invariance.failed_rows(task.set, task.spec, task.key,
                                                                              task.hash, note), task.units, 0.0), None


class _Dask:
    """dask.distributed: an existing cluster at ``scheduler``, or a LocalCluster of ``jobs`` processes."""

    name = "dask"

    def __init__(self, jobs: int | None = None, scheduler: str | None = None) -> None:
        try:
            import distributed
        except ImportError:
            raise ConfigError("--executor dask: dask.distributed is not installed; install the extra: "
                              "pip install 'ldbench[dask]'") from None
        self.distributed = distributed
        self.cluster = None
        try:
            if scheduler:
                self.client = distributed.Client(scheduler, timeout="20s")
            else:
                workers = jobs or os.cpu_count() or 1
                self.cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                        dashboard_address=None, silence_logs=40)
                self.client = distributed.Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def put(self, payload: Payload):
        return self.client.scatter(payload, broadcast=False, hash=False)

    def map(self, calls: list[tuple]):
        futures = {}
        for i, (task, blob, plugins, limit) in enumerate(calls):
            fut = self.client.submit(run_task, task, blob, plugins, limit, pure=False,
                                     key=f"ldbench-{task.kind}-{i}-{os.getpid()}-{time.time_ns()}")
            futures[fut] = i
        for fut in self.distributed.as_completed(list(futures)):
            i = futures[fut]
            try:
                yield i, fut.result(), None
            except Exception as exc:  # noqa: BLE001 - a lost worker is reported, not fatal
                yield i, None, exc


def make_executor(kind: str, jobs: int | None = None, scheduler: str | None = None, time_limit: float = 10.0):
    if kind not in EXECUTORS:
        raise ConfigError(f"--executor {kind!r} is unknown; the rule is one of {', '.join(EXECUTORS)}")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs!r} breaks the rule jobs >= 1")
    if scheduler and kind != "dask":
        raise ConfigError(f"--scheduler {scheduler!r} needs --executor dask (got {kind!r})")
    if kind == "serial":
        return _Serial(jobs)
    if kind == "process":
        return _Process(jobs, time_limit)
    return _Dask(jobs, scheduler)


# --- the run ---------------------------------------------------------------------------------------------------

@dataclass
class RunOutcome:
    run_dir: Path
    plan: Plan
    results: results.RunResults
    durations: dict[str, float]
    failures: list[str]
    notes: list[str]

    @property
    def ok(self) -> bool:
        return not self.failures


class _Progress:
    def __init__(self, total: int, enabled: bool | None) -> None:
        from tqdm.auto import tqdm

        # disable=None: tqdm shows the bar only when stderr is a terminal
        disable = {None: None, True: False, False: True}[enabled]
        self.bar = tqdm(total=total, unit="solve", dynamic_ncols=True, file=sys.stderr, disable=disable,
                        smoothing=0.05, mininterval=0.5)

    def phase(self, text: str) -> None:
        self.bar.set_description_str(text, refresh=False)

    def update(self, n: int) -> None:
        self.bar.update(n)

    def write(self, text: str) -> None:
        self.bar.write(text, file=sys.stderr)

    def close(self) -> None:
        self.bar.close()


def new_run_dir(root: Path, label: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = root / f"{stamp}-{label}"
    path, k = base, 2
    while path.exists():
        path = root / f"{base.name}-{k}"
        k += 1
    return path


def _config_identity(plan: Plan) -> dict[str, Any]:
    return {"config": plan.config.to_dict(), "plugins": list(plan.plugins)}


def run(config: RunConfig, out: str | Path | None = None, *, resume: bool = False, executor: str | None = None,
        jobs: int | None = None, scheduler: str | None = None, plugins: Iterable[str] = (),
        progress: bool | None = None, note: Callable[[str], None] | None = None,
        results_root: str | Path = "results") -> RunOutcome:
    """Run ``config`` into the directory ``out`` (default: a new ``results/<date>-<time>-<config>``).

    ``resume`` continues the run in ``out`` (which must hold a run of the same configuration), skipping rows
    that exist. ``progress``: None shows a bar when stderr is a terminal, True always, False never.
    """
    say = note or (lambda text: print(text, file=sys.stderr))
    started = time.perf_counter()
    durations: dict[str, float] = {}
    plan = make_plan(config, plugins, note=say, timer=durations)
    kind = executor or config.executor or DEFAULT_EXECUTOR
    jobs = jobs or config.jobs
    label = Path(config.source).stem if config.source else "run"
    if out is None:
        root = Path(results_root)
        if resume:
            runs = sorted((p for p in root.glob("*") if (p / results.RUN_FILE).is_file()), key=lambda p: p.stat().st_mtime)
            if not runs:
                raise ConfigError(f"--resume: no run under {str(root)!r} to resume; give --out DIR")
            out = runs[-1]
        else:
            out = new_run_dir(root, label)
    rd = results.RunDirectory(out)
    identity = _config_identity(plan)
    if resume:
        stored = rd.read_run()
        if stored.get("identity") != identity:
            raise ConfigError(f"--resume {str(rd.path)!r}: the configuration differs from the run being resumed "
                              f"(run it with the same --config/--sets/--methods/--plugin, or start a new run)")
        info = stored
        info["resumed"] = info.get("resumed", 0) + 1
    else:
        if (rd.path / results.RUN_FILE).exists():
            raise ConfigError(f"--out {str(rd.path)!r} holds a run already; use --resume or another directory")
        info = {"format": "ldbench-run-1", "identity": identity}
    rd.create()
    prov = results.provenance()
    info.setdefault("created", prov["date"])  # provenance is gathered once: the package versions are slow to read
    info.update({
        "state": "running", "config": plan.config.to_dict(), "plugins": list(plan.plugins),
        "executor": kind, "jobs": jobs, "provenance": prov, "plan": plan.records(),
        "notes": list(plan.notes),
        "sets": {name: {"size": len(ps), "options": ps.options, "trajectory": ps.is_trajectory}
                 for name, ps in plan.sets.items()},
        "files": dict(results.KINDS),
    })
    rd.write_run(info)

    failures: list[str] = []
    work_seconds: dict[str, dict[str, dict[str, float]]] = {}  # kind -> set -> method key -> worker seconds
    timed_out = rd.keys_with_status("timeout")  # (set, method key) with a timeout row: not timed
    solve_calls, inv_calls, timing_jobs, blobs = _work(plan, rd, token=f"{os.getpid()}-{time.time_ns()}")
    total = sum(c[0].units for c in solve_calls) + sum(c[0].units for c in inv_calls) + sum(u for _, u in timing_jobs)
    bar = _Progress(total, progress)
    try:
        if solve_calls or inv_calls:
            t0 = time.perf_counter()
            bar.phase("solving")
            with make_executor(kind, jobs, scheduler, config.time_limit_s) as ex:
                handles = {bid: ex.put(blob) for bid, blob in blobs.items()}
                calls = [(task, handles[task.payload], plan.plugins, config.time_limit_s)
                         for task, _ in solve_calls + inv_calls]
                for i, res, exc in ex.map(calls):
                    task = calls[i][0]
                    if exc is not None:
                        failures.append(f"{task.kind} {task.set} {task.key}: {type(exc).__name__}: {exc}")
                        bar.write(f"ldbench: piece of work failed: {failures[-1]}")
                    else:
                        rd.write_chunk("solutions" if res.kind == "solve" else "invariance", res.frame)
                        if res.kind == "solve" and (np.asarray(res.frame["status"]) == "timeout").any():
                            timed_out.add((task.set, task.key))
                        spent = work_seconds.setdefault(task.kind, {}).setdefault(task.set, {})
                        spent[task.key] = spent.get(task.key, 0.0) + res.seconds
                    bar.update(task.units)
            durations["solve_s"] = time.perf_counter() - t0
        if timing_jobs:
            t0 = time.perf_counter()
            bar.phase("timing")
            tc = config.timing
            for pm, units in timing_jobs:
                t1 = time.perf_counter()
                if (pm.set, pm.key) in timed_out:
                    # A solve that overran its limit may hang in C code, where nothing can stop it in this
                    # process; the timing of such a method on such a set would be meaningless anyway.
                    tr = timing.TimingResult(pm.set, pm.key, 0, tc.rounds, *[math.nan] * 6, status="skipped",
                                             message="not timed: the accuracy part had solves over the time limit")
                else:
                    tr = timing.time_method(pm.method, plan.sets[pm.set], sample=tc.sample, rounds=tc.rounds,
                                            batch=tc.batch, time_limit=config.time_limit_s)
                row = tr.row()
                row.update(method=pm.method.name, method_hash=pm.hash)
                samples = tr.samples()
                if len(samples["instance"]):
                    n = len(samples["instance"])
                    samples.update({c: np.full(n, v, dtype=object) for c, v in
                                    (("set", pm.set), ("method_key", pm.key), ("method_hash", pm.hash))})
                    rd.write_chunk("timing_samples", samples)
                rd.write_chunk("timings", pd.DataFrame([row]))  # last: its presence marks the job as done
                spent = work_seconds.setdefault("timing", {}).setdefault(pm.set, {})
                spent[pm.key] = time.perf_counter() - t1
                bar.update(units)
            durations["timing_s"] = time.perf_counter() - t0
    finally:
        bar.close()

    t0 = time.perf_counter()
    current, order = plan.current_hashes, plan.order
    tim = rd.combine("timings", current, order)
    inv = rd.combine("invariance", current, order)
    samples = rd.combine_table("timing_samples", current, order)
    rd.finish("timing_samples", samples)
    sol_table = results.merge_timings(rd.combine_table("solutions", current, order), tim)
    rd.finish("solutions", sol_table)
    rd.finish("timings", tim)
    rd.finish("invariance", inv)
    sol = sol_table.to_pandas()
    expected = sum(len(plan.sets[m.set]) for m in plan.methods)
    complete = not failures and len(sol) == expected
    if complete:
        rd.remove_chunks()
    durations["combine_s"] = time.perf_counter() - t0
    durations["total_s"] = time.perf_counter() - started
    info["state"] = "complete" if complete else "incomplete"
    info["rows"] = {"solutions": len(sol), "expected": expected, "timings": len(tim), "invariance": len(inv)}
    info["durations"] = {k: round(v, 3) for k, v in durations.items()}
    info["failures"] = failures
    info["work_seconds"] = {kind: {name: {k: round(v, 4) for k, v in per.items()} for name, per in sets.items()}
                            for kind, sets in work_seconds.items()}
    info["finished"] = results.now()
    rd.write_run(info)
    loaded = results.RunResults(rd.path, info, sol, tim, inv, samples.to_pandas())
    return RunOutcome(rd.path, plan, loaded, durations, failures, plan.notes)


def _work(plan: Plan, rd: results.RunDirectory, token: str):
    """The pieces of work not done yet: solve calls, invariance calls, timing jobs, and the payload blobs."""
    config = plan.config
    done_rows = rd.done_keys("solutions")
    done_inv = rd.done_keys("invariance")
    done_timing = rd.done_keys("timings")
    blobs: dict[int, Payload] = {}
    solve_calls, inv_calls, timing_jobs = [], [], []
    for name, pset in plan.sets.items():
        planned = plan.methods_of(name)
        if not planned:
            continue
        ref = plan.references.get(name)
        ref_all = metrics.ReferenceArrays.of(ref) if ref is not None else None
        for runs in chunk_runs(pset, config.chunk_size):
            idx = np.concatenate(runs)
            todo_by_method = []
            for pm in planned:
                todo = np.array([k for k, i in enumerate(idx) if (name, int(i), pm.key, pm.hash) not in done_rows],
                                dtype=int)
                if len(todo):
                    todo_by_method.append((pm, todo))
            if not todo_by_method:
                continue
            position = {int(i): k for k, i in enumerate(idx)}
            local_runs = [np.array([position[int(i)] for i in run]) for run in runs]
            sub_ref = None if ref_all is None else metrics.ReferenceArrays(ref_all.verdict[idx], ref_all.f[idx],
                                                                            ref_all.cost[idx])
            bid = len(blobs)
            blobs[bid] = Payload(pset[idx], idx, local_runs, sub_ref)
            for pm, todo in todo_by_method:
                task = Task("solve", name, pm.spec, pm.index, pm.key, pm.hash, bid, token, todo, len(todo))
                solve_calls.append((task, None))
        if config.invariance.enabled:
            sample = invariance.sample_indices(len(pset), config.invariance.sample)
            todo_inv = [pm for pm in planned if (name, pm.key, pm.hash) not in done_inv]
            if todo_inv and len(sample):
                bid = len(blobs)
                blobs[bid] = Payload(pset[sample], sample, [np.array([k]) for k in range(len(sample))], None)
                for pm in todo_inv:
                    units = 2 * len(invariance.CHECKS) * len(sample)
                    inv_calls.append((Task("invariance", name, pm.spec, pm.index, pm.key, pm.hash, bid,
                                           token, np.arange(len(sample)), units), None))
        if config.timing.enabled:
            count = sum(len(r) for r in timing.sample_windows(pset, config.timing.sample))
            for pm in planned:
                if (name, pm.key, pm.hash) not in done_timing:
                    timing_jobs.append((pm, count * (config.timing.rounds + 1)))
    return solve_calls, inv_calls, timing_jobs, blobs


# --- summary -----------------------------------------------------------------------------------------------------

def summary_rows(res: results.RunResults) -> list[list[str]]:
    """Per set and method configuration: rows, success %, within-limits %, honest %, median residual, median
    internal torque, solve_us (median)."""
    sol = res.solutions
    if not len(sol):
        return []
    out = []
    groups = sol.groupby(["set", "method_key"], sort=False)
    for (set_name, key), g in groups:
        out.append([
            set_name, key, str(len(g)),
            f"{100 * (g['status'] == 'solved').mean():.1f}",
            f"{100 * g['within_limits'].mean():.1f}",
            f"{100 * g['honest'].mean():.1f}",
            _num(g["residual"].median(), "e"),
            _num(g["internal_torque"].median(), "g"),
            _num(g["solve_us"].iloc[0] if g["solve_us"].notna().any() else math.nan, "g"),
        ])
    return out


SUMMARY_HEADER = ["set", "method", "rows", "solved %", "in limits %", "honest %", "residual", "int. torque N·m",
                  "solve µs"]


def _num(x: float, style: str) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.1e}" if style == "e" else f"{x:.3g}"
