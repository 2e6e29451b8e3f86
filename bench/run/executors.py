"""Executors of the pieces of work: ``serial`` (the main process), ``process`` (a pool of spawned worker
processes with a watchdog) and ``dask`` (``dask.distributed``). Each maps pieces of work to
``ldbench.bench.run.worker.run_task`` and yields ``(i, TaskResult, exception)`` as pieces finish;
``map(calls, before)`` calls ``before(task)`` just before a piece is first handed out (the run passes the
timeout streak of its method on its set that way).

The ``process`` executor isolates what a method does to its process:

- a worker whose call has not returned ``limit + grace`` seconds after it started (a hang in C code, which
  no signal interrupts) is stopped: that instance is recorded as ``timeout``;
- a worker that dies (``os._exit``, a segfault, the kernel's OOM killer): the instance it was solving is
  recorded as ``error`` ("worker process died (exit code N)" / "(signal S)");

and in both cases the rows the worker had finished (it sends them as it goes, at least every
``worker.FLUSH_S`` seconds) are kept and the rest of the piece goes to a fresh worker. A worker that dies
outside any call of a method gets its piece once more; a second such death fails the piece. Workers die
with the main process, however it ends (``guard.die_with_parent``).
"""

from __future__ import annotations

import os
import pickle
import signal
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator

import numpy as np

from ldbench.bench import ConfigError

from . import guard, worker
from .config import EXECUTORS
from .guard import PHASES, Limits, describe_exit
from .plan import DIED, Blob, Task
from .worker import run_task

DEFAULT_EXECUTOR = "process"


class _Serial:
    """Runs each task in the main process when its result is asked for. A method that ends the process
    ends the run; ``inflight`` (an ``InFlight`` record) lets ``--resume`` record that instance and go on."""

    name = "serial"

    def __init__(self, jobs: int | None = None, inflight=None) -> None:
        self.workers = 1
        self.inflight = inflight

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def put(self, blob: bytes):
        return blob

    def map(self, calls: list[tuple], before: Callable | None = None,
            workers: int | None = None) -> Iterator[tuple[int, Any, BaseException | None]]:
        for i, (task, blob, plugins, limits) in enumerate(calls):
            if before is not None:
                task = before(task)
            limits = replace(limits, memory_mb=0)  # a cap would outlive the call in this process
            beat = self.inflight.begin(task) if self.inflight is not None else None
            try:
                yield i, run_task(task, blob, plugins, limits, heartbeat=beat), None
            finally:
                if self.inflight is not None:
                    self.inflight.end()


def _worker_init() -> None:
    # Workers share the cores with each other: one BLAS thread each (the matrices are 6 x 12 anyway).
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def warm(plugins: tuple[str, ...], specs: list[tuple[str, int, str]], sets: list[tuple[str, dict]] = ()) -> list[str]:
    """Build the method configurations ``specs`` ((spec, index, hash)) as the pieces will, and call each
    family's ``warm_up`` once, so that imports and compiled kernels are loaded before the first piece; for
    each of ``sets`` ((name, options), sets whose pieces this worker builds) build ``WARM_INSTANCES``
    instances and their reference (the solvers' imports and first calls). Returns what failed, one line each."""
    failed: list[str] = []
    from ldbench.bench.grade import metrics, reference_batch

    metrics.kernels_ready()  # the compiled passes, loaded and checked once (never raise; the driver says why not)
    reference_batch.residuals_ready()
    for name, options in sets:
        try:
            from ldbench import problems
            from ldbench.bench.grade import reference

            # a few dozen instances, so that each of the reference's paths (the QP solvers, the KKT check, the
            # phase one of an infeasible instance) has run once before the first piece
            reference.warm_up()
            size = min(WARM_INSTANCES, problems.set_size(name, **options))
            reference.compute_reference(problems.get_slice(name, 0, size, **options))
        except Exception as exc:  # noqa: BLE001 - the pieces will meet it again and say so
            failed.append(f"set {name}: {type(exc).__name__}: {exc}")
    done: set[type] = set()
    for spec, index, hash_ in specs:
        try:
            family = type(worker._worker_method(plugins, spec, index, hash_))
            if family not in done:
                done.add(family)
                family.warm_up()
        except Exception as exc:  # noqa: BLE001 - the method's rows will say what is wrong
            failed.append(f"{spec}: {type(exc).__name__}: {exc}")
    return failed


def _pool_worker(conn, beat, parent: int) -> None:
    """The loop of one ``process`` worker: receive (i, call), send (i, "partial", rows) while solving and
    (i, "ok", TaskResult) or (i, "error", exc) at the end."""
    guard.die_with_parent(parent)
    _worker_init()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's business
    worker.HEARTBEAT = beat
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        if message[0] == "warm":
            conn.send((-1, "ready", warm(*message[1:])))
            continue
        i, (task, blob, plugins, limits) = message
        report = (lambda rows, i=i: conn.send((i, "partial", rows))) if task.kind == "solve" else None
        try:
            answer = ("ok", run_task(task, blob, plugins, limits, report=report))
        except BaseException as exc:  # noqa: BLE001 - reported to the main process
            answer = ("error", _portable(exc))
        try:
            conn.send((i, *answer))
        except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
            conn.send((i, "error", RuntimeError(f"result cannot be sent back: {type(exc).__name__}: {exc}")))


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
    partial: dict = field(default_factory=dict)  # rows the worker sent for the piece in progress
    recent: deque = field(default_factory=lambda: deque(maxlen=AFFINITY))  # payloads it had last


WARM_INSTANCES = 64  # instances of each set a worker builds, with their reference, while warming up
AFFINITY = 4   # payloads a worker is taken to keep (``worker._GRADING``, ``plan._BUILT`` keep at least as many)
LOOKAHEAD = 64  # queued pieces looked at when one is chosen for a worker


def _pick(queue: deque, w: _Worker, others: list[_Worker]) -> tuple:
    """The next piece for ``w``: among the first ``LOOKAHEAD`` queued, one of a payload ``w`` had last (its
    unpickled grading copy, or the instances and reference it built, are still there), else one of a
    payload no other worker has had, else the first. The methods of one piece so go to one worker, which
    builds (``plan.built_payload``) and unpickles the piece once instead of once per worker."""
    taken = {p for o in others for p in o.recent}
    fallback = None
    for k, (i, call) in enumerate(queue):
        if k >= LOOKAHEAD:
            break
        payload = call[0].payload
        if payload in w.recent:
            fallback = k
            break
        if fallback is None and payload not in taken:
            fallback = k
    k = fallback or 0
    queue.rotate(-k)
    item = queue.popleft()
    queue.rotate(k)
    return item


class _Process:
    """A pool of worker processes over the machine's cores (``spawn``: nothing inherited from the main
    process's threads), with the watchdog and crash isolation of the module docstring."""

    name = "process"

    def __init__(self, jobs: int | None = None, limits: Limits | None = None) -> None:
        import multiprocessing

        self.ctx = multiprocessing.get_context("spawn")
        self.workers = jobs or os.cpu_count() or 1
        self.limits = limits or Limits()
        self.pool: list[_Worker] = []
        self.stopped = 0  # workers stopped by the watchdog
        self.died = 0     # workers that died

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
        beat = self.ctx.Array("d", guard.BEAT_SLOTS, lock=False)
        process = self.ctx.Process(target=_pool_worker, args=(child, beat, os.getpid()), daemon=True,
                                   name="ldbench-worker")
        process.start()
        child.close()
        return _Worker(process, parent, beat)

    def _stop(self, w: _Worker) -> None:
        try:
            w.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        w.process.join(2.0)
        if w.process.is_alive():
            w.process.kill()
            w.process.join()
        w.conn.close()

    def _replace(self, w: _Worker) -> int | None:
        """Stop ``w`` (if it still runs) and put a fresh worker in its place; returns w's exit code."""
        if w.process.is_alive():
            w.process.kill()
        w.process.join()
        w.conn.close()
        self.pool[self.pool.index(w)] = self._start()
        return w.process.exitcode

    def put(self, blob: bytes) -> bytes:
        return blob

    def start(self, plugins: tuple[str, ...] = (), specs: list[tuple[str, int, str]] = (),
              sets: list[tuple[str, dict]] = ()) -> list[str]:
        """Start the pool and have each worker build the planned methods and warm them up
        (``warm``: imports, compiled kernels) before any piece is timed against a limit; returns what
        failed (the pieces then meet the same error in their rows). A worker that dies meanwhile is replaced."""
        from multiprocessing.connection import wait as wait_for

        self.pool += [self._start() for _ in range(self.workers - len(self.pool))]
        waiting = []
        for w in self.pool:
            try:
                w.conn.send(("warm", plugins, list(specs), list(sets)))
                waiting.append(w)
            except (OSError, BrokenPipeError):
                self._replace(w)
        failed: list[str] = []
        while waiting:
            ready = set(wait_for([w.conn for w in waiting] + [w.process.sentinel for w in waiting]))
            for w in [w for w in waiting if w.conn in ready or w.process.sentinel in ready]:
                waiting.remove(w)
                try:
                    _, _, problems_found = w.conn.recv()
                    failed += [f for f in problems_found if f not in failed]
                except (EOFError, OSError):
                    self._replace(w)
        return failed

    def _receive(self, w: _Worker):
        """Drain w's pipe: ("ok", result) / ("error", exc) when the piece ended, ("died", None) when the
        worker is gone, None when it only sent finished rows."""
        while True:
            try:
                if not w.conn.poll():
                    return None if w.process.is_alive() else ("died", None)
                _, state, value = w.conn.recv()
            except (EOFError, OSError):
                return "died", None
            if state == "partial":
                w.partial.update(value)
                continue
            return state, value

    def _lost(self, w: _Worker, status: str, message_of: Callable[[str], str]):
        """The piece of ``w`` after its worker was lost: ("retry", call) or ("result", TaskResult) or
        ("failed", exc). ``message_of(phase)`` words the row of the instance that was running."""
        i, call = w.busy
        task: Task = call[0]
        position, kill_at, code, run_end = int(w.beat[0]), w.beat[1], int(w.beat[2]), int(w.beat[3])
        phase = PHASES[code] if 0 <= code < len(PHASES) else "a call"
        partial, w.busy, w.partial = w.partial, None, {}
        exit_code = self._replace(w)
        message = message_of(phase, exit_code, task.kind)
        if task.kind != "solve":
            return "result", worker.lost_result(task, status, message)
        forced = {**task.forced, **partial}
        if phase == "solve_batch" and task.batch:  # the piece's batch: the piece is solved again call by call
            return "retry", (replace(task, forced=forced, batch=False), *call[1:])
        if kill_at > 0 and position >= 0:
            todo = {int(k) for k in task.todo}
            hit = [position] if phase == "solve" else [k for k in range(position, max(run_end, position + 1))
                                                       if k in todo and k not in forced]
            forced.update({k: (status, message, None, None, np.nan) for k in hit})
            return "retry", (replace(task, forced=forced), *call[1:])
        if task.retries >= 1:
            return "failed", RuntimeError(f"{message} outside any call of the method, twice, in {task.kind} "
                                          f"{task.set} {task.key}")
        return "retry", (replace(task, forced=forced, retries=task.retries + 1), *call[1:])

    def map(self, calls: list[tuple], before: Callable | None = None, workers: int | None = None):
        """The pieces of work on up to ``workers`` processes (default: the pool's size); the pool outlives
        the call, so that the timing phase runs on a worker that has loaded the methods already, alone."""
        from multiprocessing.connection import wait as wait_for

        queue = deque(enumerate(calls))
        dispatched: set[int] = set()
        wanted = max(1, min(workers or self.workers, len(calls)))
        for w in self.pool[wanted:]:  # fewer this time: the others stop, so that nothing else runs
            self._stop(w)
        self.pool = self.pool[:wanted] + [self._start() for _ in range(wanted - len(self.pool))]

        def died_message(phase: str, code, kind: str) -> str:
            if kind == "solve":
                where = "while solving this instance" if phase == "solve" else f"during {phase}"
            else:
                where = f"during {phase} in the {kind} phase"
            return f"{DIED} ({describe_exit(code)}) {where}"

        while queue or any(w.busy for w in self.pool):
            for w in self.pool:
                if w.busy is None and queue:
                    i, call = _pick(queue, w, [o for o in self.pool if o is not w])
                    if call[0].payload in w.recent:
                        w.recent.remove(call[0].payload)
                    w.recent.append(call[0].payload)
                    if i not in dispatched and before is not None:
                        call = (before(call[0]), *call[1:])
                    dispatched.add(i)
                    w.busy, w.partial = (i, call), {}
                    w.beat[1] = 0.0
                    try:
                        w.conn.send(w.busy)
                    except (OSError, BrokenPipeError):  # it died idle: a fresh worker takes the piece
                        w.busy = None
                        self._replace(w)
                        queue.appendleft((i, call))
            busy = [w for w in self.pool if w.busy]
            waits = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            ready = set(wait_for(waits, timeout=0.2)) if waits else set()
            for w in busy:
                if w.conn not in ready and w.process.sentinel not in ready:
                    continue
                got = self._receive(w)
                if got is None:
                    continue
                state, value = got
                i = w.busy[0]
                if state == "died":
                    self.died += 1
                    kind, value = self._lost(w, "error", died_message)
                    if kind == "retry":
                        queue.appendleft((i, value))
                    else:
                        yield (i, value, None) if kind == "result" else (i, None, value)
                    continue
                w.busy, w.partial = None, {}
                if state == "ok" and value.restart:
                    self._replace(w)
                yield (i, value, None) if state == "ok" else (i, None, value)
            now = time.monotonic()
            for w in self.pool:
                kill_at = w.beat[1]
                if w.busy is None or kill_at <= 0 or now <= kill_at:
                    continue
                self.stopped += 1
                i = w.busy[0]
                limit = w.beat[4]

                def stopped_message(phase: str, code, kind: str, limit=limit) -> str:
                    return (f"{phase} did not return within {limit + guard.grace(limit):g} s (time limit {limit:g} s);"
                            f" its worker process was stopped")

                kind, value = self._lost(w, "timeout", stopped_message)
                if kind == "retry":
                    queue.appendleft((i, value))
                else:
                    yield (i, value, None) if kind == "result" else (i, None, value)


INLINE_BYTES = 64 * 1024  # a payload up to this size (a piece's recipe) is sent with each task, not scattered


class _Dask:
    """dask.distributed: an existing cluster at ``scheduler``, or a LocalCluster of ``jobs`` processes.
    Dask retries a piece whose worker died and then reports it failed: no crash isolation per instance.
    A payload the cluster keeps (scattered: the instances of a piece the driver built) is lost with its
    worker, and so are the pieces of work that need it; a recipe is small and travels with each task."""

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

    def put(self, blob):
        if isinstance(blob, Blob):  # pickled here once; the cluster keeps it from now on
            data, blob.value = blob.get(), None
        else:
            data = blob
        if len(data) <= INLINE_BYTES:
            # A recipe travels with each task: a piece scattered to a worker is lost with it, and every task
            # of the piece (every method's) would be cancelled with it instead of running elsewhere.
            return data
        return self.client.scatter(data, broadcast=False, hash=False)

    def map(self, calls: list[tuple], before: Callable | None = None, workers: int | None = None):
        pending = deque(enumerate(calls))
        futures = {}
        done = self.distributed.as_completed()

        def submit() -> None:
            i, (task, blob, plugins, limits) = pending.popleft()
            if before is not None:
                task = before(task)
            fut = self.client.submit(run_task, task, blob, plugins, replace(limits, memory_mb=0), pure=False,
                                     key=f"ldbench-{task.kind}-{i}-{os.getpid()}-{time.time_ns()}")
            futures[fut] = i
            done.add(fut)

        for _ in range(min(len(pending), 2 * self.workers)):
            submit()
        for fut in done:
            i = futures.pop(fut)
            try:
                yield i, fut.result(), None
            except Exception as exc:  # noqa: BLE001 - a lost worker is reported, not fatal
                yield i, None, exc
            if pending:
                submit()


def make_executor(kind: str, jobs: int | None = None, scheduler: str | None = None, limits: Limits | None = None,
                  inflight=None, check_only: bool = False):
    """The executor ``kind`` (``ConfigError`` for bad choices; ``check_only``: only check them)."""
    if kind not in EXECUTORS:
        raise ConfigError(f"--executor {kind!r} is unknown; the rule is one of {', '.join(EXECUTORS)}")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs!r} breaks the rule jobs >= 1")
    if scheduler and kind != "dask":
        raise ConfigError(f"--scheduler {scheduler!r} needs --executor dask (got {kind!r})")
    if check_only:
        return None
    if kind == "serial":
        return _Serial(jobs, inflight)
    if kind == "process":
        return _Process(jobs, limits)
    return _Dask(jobs, scheduler)
