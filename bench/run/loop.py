"""The run matrix: sets x method configurations, solved, graded, timed and written (DESIGN sections 5-7).

A run takes the lock of its directory (``lock``) before anything else, then has four phases:

1. **plan**: build every set once, expand the configuration's method strings per set (a family whose
   ``requires`` are missing is skipped with a note), fetch each set's reference optimum
   (``ldbench.bench.grade.reference.get_reference``, cached on disk by that module);
2. **accuracy**: pieces of work of up to ``chunk_size`` instances x one method configuration (a trajectory
   is never split), solved by an executor (``serial``, ``process`` or ``dask``). Each piece ships its
   instances as pickled bytes (pickled once, shared by every method of the set) and its slice of the
   reference; each method solves its own unpickled copy and is graded on another (``worker``). Every call
   runs under ``guard``: time limits for ``prepare``, ``reset`` and ``solve`` (SIGALRM where possible, a
   late return classified when it comes, and the ``process`` executor's watchdog for a hang in C code),
   anything raised is the row's ``error``, and after ``limits.consecutive_timeouts`` timeouts in a row a
   method's remaining instances on the set are skipped. The ``process`` executor keeps the rows of a worker
   that dies and records the instance it was on as ``error``. The invariance checks run on the same
   executor;
3. **timing**: one job at a time, after the accuracy part, on one worker of the same pool (the others
   stop; ``dask``: one local worker process; ``serial``: the main process), so that a method that ends
   its process costs only its own timing row (``ldbench.bench.run.timing``);
4. **combine**: the chunks become ``solutions.parquet``, ``timings.parquet`` and ``invariance.parquet``,
   the timing columns are joined onto the solutions, and a summary is returned.

With ``--executor serial`` everything runs in the calling process, so a method that ends the process
ends the run there; ``inflight`` keeps a record of the call, and ``--resume`` records that instance as
``error`` and goes on. ``run(config, ...)`` is the entry point; ``ldbench run`` is a thin layer over it.
"""

from __future__ import annotations

import contextlib
import faulthandler
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pandas as pd

from ldbench.bench import ConfigError, ResultsError
from ldbench.bench.grade import metrics, reference_batch

from . import combine, guard, inflight, results, timing, worker
from .config import RunConfig
from .executors import DEFAULT_EXECUTOR, make_executor
from .lock import RunLock
from .plan import DIED, Blob, PieceSet, Plan, Streak, Task, TimingSpec, make_plan, pending_work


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

    @property
    def complete(self) -> bool:
        """Every planned row is there and no piece of work failed (``ldbench run`` exits 3 otherwise)."""
        return self.results.complete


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
    """A new directory ``root/<date>-<time>-<label>`` (``-2``, ``-3``, ... if taken), created here so that two
    runs started in the same second cannot both take it."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = root / f"{stamp}-{label}"
    path, k = base, 2
    while True:
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            path = root / f"{base.name}-{k}"
            k += 1
        except OSError as exc:
            raise results.RunDirectory(path).write_failed(path, exc) from None


def resume_directory(out, results_root="results") -> Path:
    """The run ``--resume`` finishes: ``out``, or the newest run under ``results_root``."""
    if out is None:
        root = Path(results_root)
        runs = sorted((p for p in root.glob("*") if (p / results.RUN_FILE).is_file()), key=lambda p: p.stat().st_mtime)
        if not runs:
            raise ConfigError(f"--resume: no run under {str(root)!r} to resume; give --out DIR")
        return runs[-1]
    path = Path(out)
    if not path.is_dir():
        raise ResultsError(f"--resume: results directory {str(path)!r} does not exist")
    return path


def _directory(out, resume: bool, results_root, label: str) -> tuple[Path, bool]:
    """The run directory and whether this call created it."""
    if resume:
        return resume_directory(out, results_root), False
    if out is None:
        return new_run_dir(Path(results_root), label), True
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ResultsError(f"--out {str(path)!r} is a file, not a directory; give a new or empty directory")
    if path.is_dir() and not (path / results.RUN_FILE).exists():
        try:
            entries = sorted(p.name for p in path.iterdir())
        except OSError as exc:
            raise results.RunDirectory(path).write_failed(path, exc) from None
        if entries:
            raise ResultsError(f"--out {str(path)!r} holds {len(entries)} entr{'y' if len(entries) == 1 else 'ies'} "
                               f"({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''}) and no run; the rule "
                               f"is a new or empty directory, so that run files never mix with other files")
    created = not path.exists()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise results.RunDirectory(path).write_failed(path, exc) from None
    return path, created


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: ``run.json`` says ``interrupted``; ``run_dir`` is where ``--resume`` goes on."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(str(run_dir))
        self.run_dir = run_dir


def _mark_interrupted(path: Path) -> None:
    rd = results.RunDirectory(path)
    try:
        info = rd.read_run()
        if info.get("state") == "running":
            info["state"] = "interrupted"
            info["interrupted"] = results.now()
            rd.write_run(info)
    except Exception:  # noqa: BLE001 - the interrupt stands; a resume reads the chunks either way
        pass


def _limits(config: RunConfig) -> guard.Limits:
    return guard.Limits(config.time_limit_s, config.prepare_time_limit_s, config.limits.consecutive_timeouts,
                        config.limits.memory_mb)


def run(config: RunConfig, out: str | Path | None = None, *, resume: bool = False, executor: str | None = None,
        jobs: int | None = None, scheduler: str | None = None, plugins: Iterable[str] = (),
        progress: bool | None = None, note: Callable[[str], None] | None = None,
        results_root: str | Path = "results", phase: Callable[[str], None] | None = None,
        batch: bool = True, worker_pieces: bool | None = None) -> RunOutcome:
    """Run ``config`` into the directory ``out`` (default: a new ``results/<date>-<time>-<config>``).

    ``resume`` continues the run in ``out`` (which must hold a run of the same configuration), skipping rows
    that exist. ``progress``: None shows a bar when stderr is a terminal, True always, False never.
    Raises ``ResultsError`` (a ``ConfigError``) when the directory is in use by another run, damaged, or
    cannot be written; whatever was written before stays. ``phase(name)`` is called as each phase starts
    (``build``, ``reference``, ``compile``, ``workers`` (a pool started and its methods warmed up), ``accuracy``,
    ``timing``, ``combine``, then ``done``), for ``ldbench scale``.
    ``batch=False`` solves every piece call by call (the rows are the same; ``ldbench scale`` and the tests
    compare the two paths). ``worker_pieces``: the workers build the sets' pieces and their reference
    (default: with ``process`` and ``dask``, for sets that can be built piece by piece, when timing and
    invariance are off).
    """
    say = note or (lambda text: print(text, file=sys.stderr))
    kind = executor or config.executor or DEFAULT_EXECUTOR
    jobs = jobs or config.jobs
    make_executor(kind, jobs, scheduler, check_only=True)
    plugins = tuple(str(Path(p).expanduser().resolve()) for p in plugins)
    label = Path(config.source).stem if config.source else "run"
    path, created = _directory(out, resume, results_root, label)
    lock = RunLock(path)
    try:
        lock.acquire()
    except ResultsError:
        if created:
            shutil.rmtree(path, ignore_errors=True)
        raise
    # With the serial executor a method's segfault ends this process: faulthandler at least prints where.
    fault = kind == "serial" and not faulthandler.is_enabled()
    if fault:
        faulthandler.enable()
    try:
        with guard.watch_user_interrupt():
            return _run(config, path, resume, kind, jobs, scheduler, plugins, progress, say, phase or (lambda name: None),
                        batch, worker_pieces)
    except BaseException as exc:
        if created and not (path / results.RUN_FILE).exists():  # nothing of a run was written: leave no trace
            lock.release()
            shutil.rmtree(path, ignore_errors=True)
        elif isinstance(exc, KeyboardInterrupt):
            _mark_interrupted(path)
            raise RunInterrupted(path) from None
        raise
    finally:
        lock.release()
        if fault:
            faulthandler.disable()


def _run(config: RunConfig, path: Path, resume: bool, kind: str, jobs: int | None,
         scheduler: str | None, plugins: tuple[str, ...], progress: bool | None, say, phase,
         batch: bool = True, worker_pieces: bool | None = None) -> RunOutcome:
    t_start = time.perf_counter()
    durations: dict[str, float] = {}
    rd = results.RunDirectory(path)
    identity = {"config": config.to_dict(), "plugins": list(plugins)}
    if resume:
        info = rd.read_run()
        if info.get("identity") != identity:
            raise ConfigError(f"--resume {str(rd.path)!r}: the configuration differs from the run being resumed "
                              f"(run it with the same --config/--sets/--methods/--plugin, or start a new run)")
        info["resumed"] = info.get("resumed", 0) + 1
    else:
        if (rd.path / results.RUN_FILE).exists():
            raise ConfigError(f"--out {str(rd.path)!r} holds a run already; use --resume or another directory")
        info = {"format": "ldbench-run-1", "identity": identity}
    rd.create()
    # With a pool of workers (process, dask), the workers build the pieces of a set that can be built piece
    # by piece, and compute their share of its reference; the timing and invariance samples need the
    # instances in the driver.
    pieces = kind in ("process", "dask") if worker_pieces is None else worker_pieces
    pieces = pieces and not config.timing.enabled and not config.invariance.enabled
    plan = make_plan(config, plugins, note=say, timer=durations, phase=phase, worker_pieces=pieces)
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

    if kind != "dask" or scheduler is None:  # workers on this machine share this process's numba cache
        phase("compile")
        durations["compile_s"] = _warm_up(plan, say)
    limits = _limits(config)
    failures: list[str] = []
    work_seconds: dict[str, dict[str, dict[str, float]]] = {}  # kind -> set -> method key -> worker seconds
    work_parts: dict[str, dict[str, dict[str, float]]] = {}  # set -> method key -> part -> worker seconds
    lost = inflight.recover(rd.chunks)
    forced, per_call = {}, set()
    if lost is not None:
        if lost.get("phase") == "solve_batch" and lost.get("kind") == "solve":
            # the process ended in a batch: that method's pieces run call by call, which isolates the instance
            say(f"ldbench: the previous run's process ended during solve_batch of {lost.get('key')} on set "
                f"{lost.get('set')!r}; its pieces are solved call by call")
            per_call.add((lost.get("set"), lost.get("key")))
        else:
            forced = _recovered(lost, plan, rd, say)
    token = f"{os.getpid()}-{time.time_ns()}"
    solve_calls, inv_calls, timing_calls, blobs = pending_work(plan, rd, token, forced, per_call, batch)
    for line in rd.set_aside_damaged():
        say(f"ldbench: {line}")
    timed_out = rd.keys_with_status("timeout")  # (set, method key) with a timeout row: not timed
    streaks: dict[tuple[str, str], Streak] = {}
    total = sum(c[0].units for c in solve_calls + inv_calls + timing_calls)
    bar = _Progress(total, progress)
    record = inflight.InFlight(rd.chunks) if kind == "serial" else None

    def with_streak(task: Task) -> Task:
        streak = streaks.get((task.set, task.key))
        return replace(task, streak=streak) if streak is not None and task.kind == "solve" else task

    def spent(task: Task, seconds: float) -> None:
        per = work_seconds.setdefault(task.kind, {}).setdefault(task.set, {})
        per[task.key] = per.get(task.key, 0.0) + seconds

    try:
        with make_executor(kind, jobs, scheduler, limits, record) as ex:
            if (solve_calls or inv_calls) and hasattr(ex, "start"):
                phase("workers")
                t0 = time.perf_counter()
                specs = list(dict.fromkeys((m.spec, m.index, m.hash) for m in plan.methods))
                built_by_workers = [(name, ps.options) for name, ps in plan.sets.items() if isinstance(ps, PieceSet)]
                for line in ex.start(plan.plugins, specs, built_by_workers):
                    say(f"ldbench: warm-up in a worker failed ({line}); the pieces meet the same error in their rows")
                durations["workers_s"] = time.perf_counter() - t0
            if solve_calls or inv_calls:
                phase("accuracy")
                t0 = time.perf_counter()
                bar.phase("solving")
                handles = {}
                calls = []
                for task, _ in solve_calls + inv_calls:
                    if task.payload not in handles:
                        handles[task.payload] = ex.put(blobs[task.payload])
                    calls.append((task, handles[task.payload], plan.plugins, limits))
                for i, res, exc in ex.map(calls, with_streak):
                    task = calls[i][0]
                    if isinstance(blobs[task.payload], Blob):
                        blobs[task.payload].done()  # its pickle goes once every method of the piece is done
                    if exc is not None:
                        failures.append(f"{task.kind} {task.set} {task.key}: {type(exc).__name__}: {exc}")
                        bar.write(f"ldbench: piece of work failed: {failures[-1]}")
                    else:
                        rd.write_chunk("solutions" if res.kind == "solve" else "invariance", res.frame)
                        if res.kind == "solve":
                            streaks[(task.set, task.key)] = res.streak
                            if (np.asarray(res.frame["status"], dtype=object) == "timeout").any():
                                timed_out.add((task.set, task.key))
                        spent(task, res.seconds)
                        by_key = work_parts.setdefault(task.set, {}).setdefault(task.key, {})
                        for part, seconds in res.parts.items():  # the workers' seconds, by part
                            durations[f"worker_{part}_s"] = durations.get(f"worker_{part}_s", 0.0) + seconds
                            by_key[part] = by_key.get(part, 0.0) + seconds
                    bar.update(task.units)
                durations["solve_s"] = time.perf_counter() - t0
            if timing_calls:
                phase("timing")
                t0 = time.perf_counter()
                bar.phase("timing")
                # on one worker of the same pool (dask: one local worker process of its own), alone
                _time(plan, rd, timing_calls, blobs, timed_out, limits, ex if kind != "dask" else None, bar,
                      spent, failures)
                durations["timing_s"] = time.perf_counter() - t0
    finally:
        bar.close()
        if record is not None:
            record.close()

    phase("combine")
    t0 = time.perf_counter()
    current, order = plan.current_hashes, plan.order
    tim = rd.combine("timings", current, order)
    inv = rd.combine("invariance", current, order)
    samples = rd.combine_table("timing_samples", current, order)
    rd.finish("timing_samples", samples)
    rows = combine.write_solutions(rd, current, order, tim)  # streamed: the rows are not held in memory
    rd.finish("timings", tim)
    rd.finish("invariance", inv)
    expected = sum(len(plan.sets[m.set]) for m in plan.methods)
    complete = not failures and rows == expected
    if complete:
        rd.remove_chunks()
    durations["combine_s"] = time.perf_counter() - t0
    durations["total_s"] = time.perf_counter() - t_start
    info["state"] = "complete" if complete else "incomplete"
    info["rows"] = {"solutions": rows, "expected": expected, "timings": len(tim), "invariance": len(inv)}
    info["durations"] = {k: round(v, 3) for k, v in durations.items()}
    info["failures"] = failures
    info["work_seconds"] = {kind: {name: {k: round(v, 4) for k, v in per.items()} for name, per in sets.items()}
                            for kind, sets in work_seconds.items()}
    # the accuracy phase's worker-seconds by part: building pieces (build, reference), in the method's calls
    # (method), the grading copy of a piece and its instances' parts (grading_copy, once per piece), the whole
    # task (task); the rest of a task is the harness
    info["work_parts"] = {name: {k: {part: round(v, 4) for part, v in parts.items()} for k, parts in per.items()}
                          for name, per in work_parts.items()}
    info["finished"] = results.now()
    rd.write_run(info)
    phase("done")
    loaded = results.RunResults(rd.path, info, None, tim, inv, samples.to_pandas(), rows=rows)
    return RunOutcome(rd.path, plan, loaded, durations, failures, plan.notes)


def _warm_up(plan: Plan, say) -> float:
    """Each planned method family's ``warm_up`` once, here, before any worker starts: kernels compiled on a
    first run land in numba's cache, where every worker then finds them (one compilation per run, not one
    per worker, and none inside a timed or time-limited call). A warm-up that fails is noted; the method's
    own calls then meet the same error in their rows. Returns the seconds spent."""
    t0 = time.perf_counter()
    # grading's and the reference's compiled passes, into numba's cache for the workers; said once if not used
    for why, what in ((metrics.kernels_reason(), "grading runs numpy's passes"),
                      (reference_batch.residuals_reason(), "the reference's residuals run in numpy")):
        if why:
            say(f"ldbench: {what} (slower, the same numbers): {why}")
    done: set[type] = set()
    for pm in plan.methods:
        family = type(pm.method)
        if family in done:
            continue
        done.add(family)
        try:
            family.warm_up()
        except Exception as exc:  # noqa: BLE001 - a plugin's warm-up: its rows will say what is wrong
            say(f"ldbench: warm-up of {family.name!r} failed ({type(exc).__name__}: {exc}); its calls compile "
                f"on first use")
    return time.perf_counter() - t0


def _time(plan: Plan, rd: results.RunDirectory, calls: list, blobs: dict, timed_out: set, limits: guard.Limits,
          ex, bar: _Progress, spent, failures: list[str]) -> None:
    """The timing phase: each (set, method configuration) timed alone, on one worker of the executor ``ex``
    (None: a process executor of one worker, made here)."""
    methods = {(m.set, m.key): m for m in plan.methods}
    todo = []
    for task, _ in calls:
        if (task.set, task.key) in timed_out:
            # A solve that overran its limit may hang in C code; the timing of such a method on such a set
            # would be meaningless anyway.
            nan = math.nan
            tr = timing.TimingResult(task.set, task.key, 0, task.timing.rounds, *[nan] * 6, status="skipped",
                                     message="not timed: the accuracy part had solves over the time limit")
            _write_timing(rd, methods[(task.set, task.key)], {"row": tr.row(), "samples": tr.samples()})
            bar.update(task.units)
        else:
            todo.append(task)
    if not todo:
        return
    with contextlib.ExitStack() as stack:
        if ex is None:
            ex = stack.enter_context(make_executor("process", 1, None, limits))
        handles = {}
        jobs = []
        for task in todo:
            if task.payload not in handles:
                handles[task.payload] = ex.put(blobs[task.payload])
            jobs.append((task, handles[task.payload], plan.plugins, limits))
        for i, res, exc in ex.map(jobs, workers=1):
            task = jobs[i][0]
            if exc is not None:
                failures.append(f"timing {task.set} {task.key}: {type(exc).__name__}: {exc}")
                bar.write(f"ldbench: piece of work failed: {failures[-1]}")
            else:
                _write_timing(rd, methods[(task.set, task.key)], res.frame)
                spent(task, res.seconds)
            bar.update(task.units)


def _write_timing(rd: results.RunDirectory, pm, frame: dict) -> None:
    row = dict(frame["row"])
    row.update(method=pm.method.name, method_hash=pm.hash)
    samples = frame["samples"]
    if len(samples["instance"]):
        n = len(samples["instance"])
        samples = {**samples, **{c: np.full(n, v, dtype=object) for c, v in
                                 (("set", pm.set), ("method_key", pm.key), ("method_hash", pm.hash))}}
        rd.write_chunk("timing_samples", samples)
    rd.write_chunk("timings", pd.DataFrame([row]))  # last: its presence marks the job as done


def _recovered(lost: dict, plan: Plan, rd: results.RunDirectory, say) -> dict:
    """Rows for the call during which an earlier run's process died (``--executor serial``): forced rows of
    the accuracy phase, or the failed rows of an invariance or timing job written here."""
    current = {(m.set, m.key): m for m in plan.methods}
    pm = current.get((lost.get("set"), lost.get("key")))
    if pm is None or pm.hash != lost.get("hash"):
        return {}  # the method changed since: its rows are solved again anyway
    what = f"{lost['phase']} of {pm.key} on set {pm.set!r}" + (
        f" (instance {', '.join(map(str, lost['instances'][:5]))})" if lost["instances"] else f" ({lost['kind']})")
    if not lost["repeated"]:
        say(f"ldbench: the previous run's process ended during {what}; it is run again (should the process die "
            f"there again, it is recorded as error)")
        return {}
    message = (f"{DIED}: the run's own process (--executor serial) ended twice during {lost['phase']} of this "
               f"method; the run was resumed past it")
    say(f"ldbench: the run's process ended twice during {what}; recorded as error")
    if lost["kind"] == "solve":
        return {(pm.set, int(i), pm.key, pm.hash): ("error", message) for i in lost["instances"]}
    task = Task(lost["kind"], pm.set, pm.spec, pm.index, pm.key, pm.hash, -1, "", np.zeros(0, dtype=int), 0)
    if lost["kind"] == "timing":
        task.timing = TimingSpec(int(lost.get("rounds", 0)), False)
        _write_timing(rd, pm, worker.lost_result(task, "error", message).frame)
    else:
        rd.write_chunk("invariance", worker.lost_result(task, "error", message).frame)
    return {}
