"""The plan of a run (phase 1 of ``ldbench.bench.run.loop``): every set built once, the configuration's
method strings expanded per set (a family whose ``requires`` are missing is skipped with a note), each set's
reference optimum (``ldbench.bench.grade.reference``, cached on disk there), and the pieces of work still
to do.

A piece of work is up to ``chunk_size`` instances x one method configuration (a trajectory is never
split). It ships its instances and its slice of the reference as pickled bytes (pickled once, shared by
every method of the set; each method unpickles its own copy), so workers neither rebuild sets nor
recompute references, and no method can change what another method gets or what it is graded on.
"""

from __future__ import annotations

import functools
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from ldbench import methods, problems
from ldbench.bench import ConfigError
from ldbench.bench.grade import invariance, metrics, reference, reference_batch
from ldbench.methods import Method, MethodError
from ldbench.problems.instance import DERIVED

from . import results, timing
from .config import RunConfig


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


class PieceSet:
    """A set the driver does not build: its workers build their pieces (``problems.get_slice``) and compute
    their share of the reference. Known here: name, options and size, and that it is not a trajectory set."""

    is_trajectory = False

    def __init__(self, name: str, options: dict, size: int) -> None:
        self.name, self.options, self.size = name, dict(options), int(size)

    def __len__(self) -> int:
        return self.size


def _pieces_possible(name: str, options: dict) -> bool:
    """Whether workers can build pieces of the set on their own: its module builds a piece without the rest
    (``build_slice``) and the set is not a trajectory set (a trajectory is never split)."""
    if getattr(problems.set_info(name).module, "build_slice", None) is None:
        return False
    n = problems.set_size(name, **options)
    return n == 0 or not problems.get_slice(name, 0, 1, **options).is_trajectory


def make_plan(config: RunConfig, plugins: Iterable[str] = (), *, with_reference: bool = True,
              note: Callable[[str], None] | None = None, timer: dict | None = None,
              phase: Callable[[str], None] | None = None, worker_pieces: bool = False) -> Plan:
    """Resolve ``config`` into sets and configured methods (``MethodError`` / ``ConfigError`` on bad names);
    ``phase("build")`` and ``phase("reference")`` are called as those parts start. ``worker_pieces``: a set
    that workers can build piece by piece (``_pieces_possible``) is left to them (a ``PieceSet``), reference
    included."""
    phase = phase or (lambda name: None)
    plugins = tuple(str(Path(p).expanduser().resolve()) for p in plugins)
    registry = methods.discover(plugins)
    notes: list[str] = []
    say = note or (lambda text: None)
    expanded: dict[str, list[Method]] = {}
    skipped: set[str] = set()
    planned: list[PlannedMethod] = []
    hashes: dict[int, str] = {}
    for spec in config.sets:
        seen: dict[str, Method] = {}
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
                expanded[text] = methods.expand(text, max_configurations=config.limits.configurations)
            for index, method in enumerate(expanded[text]):
                if method.key in seen:
                    if not _same_configuration(seen[method.key], method):
                        raise MethodError(f"method {text!r}: two configurations share the key {method.key!r} but "
                                          f"differ in their parameters; give them values that tell them apart")
                    continue
                seen[method.key] = method
                if id(method) not in hashes:
                    hashes[id(method)] = results.method_hash(method)
                planned.append(PlannedMethod(spec.name, text, index, method, hashes[id(method)]))
    # Sets are built once the method strings are known to be good (a typo should not cost the build).
    phase("build")
    t0 = time.perf_counter()
    sets = {spec.name: (PieceSet(spec.name, spec.options, problems.set_size(spec.name, **spec.options))
                        if worker_pieces and _pieces_possible(spec.name, spec.options)
                        else problems.get_set(spec.name, **spec.options)) for spec in config.sets}
    for name, pset in sets.items():
        if len(pset) > config.limits.instances:  # a set whose module could not say its size in advance
            raise ConfigError(f"set {name!r} has {len(pset)} instances; the limit is {config.limits.instances} "
                              f"(limits.instances in the run configuration)")
    if timer is not None:
        timer["build_sets_s"] = time.perf_counter() - t0
    references: dict[str, Any] = {}
    if with_reference:
        phase("reference")
        t0 = time.perf_counter()
        for name in sets:
            if any(m.set == name for m in planned) and not isinstance(sets[name], PieceSet):
                references[name] = reference.get_reference(sets[name])
        if timer is not None:
            timer["reference_s"] = time.perf_counter() - t0
    return Plan(config, sets, planned, references, plugins, notes)


def _same_configuration(a: Method, b: Method) -> bool:
    if type(a) is not type(b) or set(a.params) != set(b.params):
        return False
    from ldbench.methods.base import _same
    return all(_same(a.params[k], b.params[k]) for k in a.params)


def piece_bounds(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of consecutive pieces of up to ``chunk_size`` of n instances."""
    return [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]


def chunk_runs(pset: problems.ProblemSet, chunk_size: int) -> list[list[np.ndarray]]:
    """The set cut into chunks of runs (index arrays solved in order with ``reset`` before each run):
    every instance its own run, or for a trajectory set every trajectory; a chunk holds whole runs, up to
    ``chunk_size`` instances (a longer trajectory is one chunk by itself). Where every instance is its own
    run, a chunk is one (k, 1) index array, whose rows are its runs (no Python object per instance). A set the
    workers build (``PieceSet``) is cut by ``piece_bounds`` instead."""
    if pset.columns is not None and not pset.is_trajectory:
        # every instance its own run: one (k, 1) array per chunk, whose rows are the runs
        return [np.arange(a, b).reshape(-1, 1) for a, b in piece_bounds(len(pset), chunk_size)]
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

    pset: problems.ProblemSet | None  # the chunk's instances (positions 0..k-1)
    indices: np.ndarray | None       # their indices in the whole set (None with a recipe: its range)
    runs: list[np.ndarray] | None    # runs as positions into ``pset`` (None with a recipe: one per instance)
    reference: metrics.ReferenceArrays | None
    # the worker builds the instances (``problems.SliceRecipe.build``) and their reference (a PieceSet)
    recipe: problems.SliceRecipe | None = None


DIED = "worker process died"  # the start of the message of a row whose solve ended its worker process


@dataclass
class Streak:
    """Consecutive timeouts (``kind="timeout"``) or worker deaths (``"died"``) of one method on one set."""

    kind: str = ""
    count: int = 0

    def add(self, status: str, message: str) -> None:
        kind = "timeout" if status == "timeout" else "died" if status == "error" and message.startswith(DIED) else ""
        if not kind:
            self.kind, self.count = "", 0
        elif kind == self.kind:
            self.count += 1
        else:
            self.kind, self.count = kind, 1

    def skipped(self, limit: int) -> tuple[str, str] | None:
        """The row of an instance not run because of the streak, or None."""
        if not limit or self.count < limit:
            return None
        if self.kind == "timeout":
            return "timeout", f"skipped after {limit} consecutive timeouts"
        return "error", f"skipped after {limit} consecutive worker deaths ({DIED} on each)"


@dataclass
class TimingPayload:
    """What a timing job needs: the sampled instances (pickled) as runs of positions, their indices in the
    set, and the whole set (pickled; unpickled only to measure ``batch_ns``)."""

    runs: list[np.ndarray]
    indices: np.ndarray
    sample: bytes
    whole: bytes = b""


@dataclass
class TimingSpec:
    rounds: int
    batch: bool
    extra: dict = field(default_factory=dict)


@dataclass
class Task:
    kind: str            # "solve", "invariance" or "timing"
    set: str
    spec: str
    index: int
    key: str
    hash: str
    payload: int         # id of the payload blob
    token: str           # identifies the run, so a worker keeps a grading copy of a payload once per run
    todo: np.ndarray | range  # positions of the payload still to do (solve), or all (invariance, timing)
    units: int
    # position -> (status, message, f or None, eps or None, iterations): rows not to solve (see solve_runs)
    forced: dict[int, tuple] = field(default_factory=dict)
    streak: Streak = field(default_factory=Streak)  # timeouts / deaths in a row before this piece
    timing: TimingSpec | None = None
    retries: int = 0     # times the piece was given to a fresh worker after its worker died outside a call
    # payload positions -> set indices (a range for a piece built from a recipe)
    instances: np.ndarray | range = field(default_factory=lambda: np.zeros(0, dtype=int))
    batch: bool = True   # a method with the capability "batch" may solve the piece with solve_batch
    recipe: bool = False  # the payload is a recipe: the worker builds the instances and their reference


@dataclass
class TaskResult:
    kind: str
    frame: pd.DataFrame | dict  # solution columns, the invariance rows, or {"row": ..., "samples": ...}
    units: int
    seconds: float
    streak: Streak | None = None  # solve: the streak at the end of the piece
    restart: bool = False         # the worker should start afresh (it ran short of memory)
    # solve: the worker's seconds building the piece (build, reference), in the method's calls (method) and
    # in the whole task (task)
    parts: dict = field(default_factory=dict)




def _derived(pset: problems.ProblemSet) -> problems.ProblemSet:
    """``pset`` with every cached property of its instances (``L1, L2, L, N, Y``) computed, so that they
    travel with the instances: computed once here instead of once per method in every method's copy, and
    already part of the fingerprint a method's copy is compared with. A set kept as columns travels as its
    columns alone (its instances are views made on demand where they are used): each copy of it computes
    them for the whole set once it is unpickled, where its instances are made (``ProblemSet.share_derived``,
    in the worker)."""
    if pset.columns is not None:
        return pset
    for p in pset:
        for name in DERIVED:
            getattr(p, name)
    return pset


def _blob(value) -> bytes:
    return pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)


class Blob:
    """A payload of a piece of work, pickled when it is first handed out and dropped when the last method
    that uses it is done (``done``), so that the driver holds the pickles of the pieces in flight, not of
    the run. It pickles as its bytes: a worker process receives ``bytes``."""

    def __init__(self, make: Callable[[], bytes]) -> None:
        self.make = make
        self.value: bytes | None = None
        self.users = 0

    def get(self) -> bytes:
        if self.value is None:
            self.value = self.make()
        return self.value

    def done(self) -> None:
        self.users -= 1
        if self.users <= 0:
            self.value = None

    def __reduce__(self):
        return bytes, (self.get(),)


def _piece_blob(pset: problems.ProblemSet, idx: np.ndarray, runs: list[np.ndarray],
                ref_all: metrics.ReferenceArrays | None) -> bytes:
    # the derived matrices are computed on a copy of the piece, so that the driver's set does not keep them
    # (per instance, twice its own size) for the rest of the run; a set kept as columns travels without them
    # (``_derived``), and its piece ``pset[idx]`` is a copy already
    piece = pset[idx] if pset.columns is not None else _derived(pickle.loads(_blob(pset[idx])))
    return _blob(Payload(piece, idx, runs, None if ref_all is None else ref_all.take(idx)))


def pending_work(plan: Plan, rd: results.RunDirectory, token: str, forced: dict | None = None,
                 per_call: set | frozenset = frozenset(), batch: bool = True):
    """The pieces of work not done yet: solve calls, invariance calls, timing calls (each ``(Task, None)``)
    and the payload blobs (pickled bytes, by id). ``forced`` maps ``(set, instance, method_key, method_hash)``
    to ``(status, message)`` for rows to record without solving them (an instance whose solve ended the
    process of an earlier run); the methods of ``per_call`` (``(set, method_key)``) do not use ``solve_batch``, nor any method with ``batch=False``."""
    config = plan.config
    forced = forced or {}
    done_rows = _done_instances(rd)
    done_inv = rd.done_keys("invariance")
    done_timing = rd.done_keys("timings")
    blobs: dict[int, bytes] = {}
    solve_calls, inv_calls, timing_calls = [], [], []
    for name, pset in plan.sets.items():
        planned = plan.methods_of(name)
        if not planned:
            continue
        ref = plan.references.get(name)
        ref_all = metrics.ReferenceArrays.of(ref) if ref is not None else None
        recipes = {}
        if isinstance(pset, PieceSet):
            # Pieces as index ranges, each with its recipe (its generator state from one walk of the stream):
            # the driver holds nothing per instance, however large the set (``Task.instances`` and ``todo``
            # are ``range``s; the worker makes the payload's index arrays from the recipe).
            bounds = piece_bounds(len(pset), config.chunk_size)
            recipes = {r.start: r for r in problems.slice_recipes(name, bounds, **pset.options)}
            chunks = [range(a, b) for a, b in bounds]
        else:
            chunks = chunk_runs(pset, config.chunk_size)
        for runs in chunks:
            idx = runs if isinstance(runs, range) else np.concatenate(runs)
            todo_by_method = []
            for pm in planned:
                done = done_rows.get((name, pm.key, pm.hash))
                if isinstance(idx, range):  # done rows (sorted) inside the range only: nothing per instance else
                    lo, hi = np.searchsorted(done, [idx.start, idx.stop]) if done is not None else (0, 0)
                    todo = range(len(idx)) if lo == hi else np.flatnonzero(~np.isin(np.asarray(idx), done[lo:hi]))
                else:
                    todo = np.arange(len(idx)) if done is None else np.flatnonzero(~np.isin(idx, done))
                if len(todo):
                    todo_by_method.append((pm, todo))
            if not todo_by_method:
                continue
            bid = len(blobs)
            if isinstance(pset, PieceSet):  # a recipe of a few hundred bytes, not the instances
                blobs[bid] = _blob(Payload(None, None, None, None, recipes[idx.start]))
            else:
                if isinstance(runs, np.ndarray):  # one instance per run, in order
                    local_runs = np.arange(len(idx)).reshape(-1, 1)
                else:
                    position = {int(i): k for k, i in enumerate(idx)}
                    local_runs = [np.array([position[int(i)] for i in run]) for run in runs]
                blobs[bid] = Blob(functools.partial(_piece_blob, pset, idx, local_runs, ref_all))
            if isinstance(blobs[bid], Blob):
                blobs[bid].users = len(todo_by_method)
            for pm, todo in todo_by_method:
                task = Task("solve", name, pm.spec, pm.index, pm.key, pm.hash, bid, token, todo, len(todo),
                            instances=idx, batch=batch and (name, pm.key) not in per_call,
                            recipe=isinstance(pset, PieceSet))
                if forced:
                    task.forced = {k: (*forced[(name, int(idx[k]), pm.key, pm.hash)], None, None, np.nan)
                                   for k in todo if (name, int(idx[k]), pm.key, pm.hash) in forced}
                solve_calls.append((task, None))
        if config.invariance.enabled:
            sample = invariance.sample_indices(len(pset), config.invariance.sample)
            todo_inv = [pm for pm in planned if (name, pm.key, pm.hash) not in done_inv]
            if todo_inv and len(sample):
                bid = len(blobs)
                blobs[bid] = _blob(Payload(_derived(pset[sample]), sample, [np.array([k]) for k in range(len(sample))],
                                           None))
                for pm in todo_inv:
                    units = 2 * len(invariance.CHECKS) * len(sample)
                    inv_calls.append((Task("invariance", name, pm.spec, pm.index, pm.key, pm.hash, bid,
                                           token, np.arange(len(sample)), units, instances=sample), None))
        if config.timing.enabled:
            todo_timing = [pm for pm in planned if (name, pm.key, pm.hash) not in done_timing]
            if todo_timing:
                windows = timing.sample_windows(pset, config.timing.sample)
                indices = np.concatenate(windows) if windows else np.zeros(0, dtype=int)
                where = {int(i): k for k, i in enumerate(indices)}
                runs = [np.array([where[int(i)] for i in w]) for w in windows]
                batch = config.timing.batch and any("batch" in pm.method.capabilities for pm in todo_timing)
                bid = len(blobs)
                whole = _blob(_derived(pset)) if batch else b""
                blobs[bid] = _blob(TimingPayload(runs, indices, _blob(_derived(pset[indices])), whole))
                units = len(indices) * (config.timing.rounds + 1)
                spec = TimingSpec(config.timing.rounds, config.timing.batch)
                for pm in todo_timing:
                    timing_calls.append((Task("timing", name, pm.spec, pm.index, pm.key, pm.hash, bid, token,
                                              np.arange(len(indices)), units, timing=spec, instances=indices), None))
    return solve_calls, inv_calls, timing_calls, blobs


def _done_instances(rd: results.RunDirectory) -> dict[tuple[str, str, str], np.ndarray]:
    """The instances with a solution row already, per (set, method_key, method_hash), sorted."""
    done: dict[tuple[str, str, str], list] = {}
    for s, i, key, hash_ in rd.done_keys("solutions"):
        done.setdefault((s, key, hash_), []).append(i)
    return {k: np.sort(np.asarray(v, dtype=np.int64)) for k, v in done.items()}


class BoundedCache(dict):
    """A dict that forgets its oldest entries once it holds more than ``entries`` of them or more than
    ``budget`` in ``size(value)`` (the newest entry is always kept): what a worker keeps of the pieces it
    had, so that its memory is bounded by the pieces' size, not by the run."""

    def __init__(self, entries: int, budget: float, size: Callable[[Any], float]) -> None:
        super().__init__()
        self.entries, self.budget, self.size = entries, budget, size

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        while len(self) > 1 and (len(self) > self.entries or sum(map(self.size, self.values())) > self.budget):
            self.pop(next(iter(self)))


_BUILT = BoundedCache(4, 32 * 2**20, len)  # built payloads (pickled), at most 32 MB of them


def built_payload(task: Task, blob: bytes) -> tuple[bytes, dict]:
    """The payload with its instances, and the seconds spent building it here (``build``: the instances and
    the payload's pickle, ``reference``; empty where nothing was built): a recipe (``Payload.recipe``,
    ``Task.recipe``) is built once per worker for every method of the piece: the instances with
    ``SliceRecipe.build`` (bit-identical to the same instances of the whole set) and their reference with
    ``reference.compute_reference``."""
    if not task.recipe:
        return blob, {}
    key = (task.token, task.payload)
    if key in _BUILT:
        return _BUILT[key], {}
    payload = pickle.loads(blob)
    reference_batch.residuals_ready()  # compiled and checked once per process, outside the piece's seconds
    t0 = time.perf_counter()
    pset = payload.recipe.build()  # a set kept as columns: its copies share their derived arrays in the worker
    t1 = time.perf_counter()
    ref = metrics.ReferenceArrays.of(reference.compute_reference(pset, keyed=False)) if len(pset) else None
    t2 = time.perf_counter()
    recipe = payload.recipe  # a piece of consecutive instances, each its own run
    built = pickle.dumps(Payload(pset, np.arange(recipe.start, recipe.stop), np.arange(len(recipe)).reshape(-1, 1), ref),
                         protocol=pickle.HIGHEST_PROTOCOL)
    _BUILT[key] = built
    # the pickle, from which each method's copy and the grading copy are made, is part of building the piece
    return built, {"build": (t1 - t0) + (time.perf_counter() - t2), "reference": t2 - t1}
