"""Closed-loop runs: scenarios x method configurations, each an episode, written into a run directory.

``simulate(scenarios, methods, out)`` runs every (scenario, method configuration) pair that the directory
does not hold yet and writes

- ``simulation.parquet``: one row per (scenario, method configuration, step), columns ``episode.COLUMNS``;
- ``simulation.json``: provenance as for ``ldbench run`` (``bench.run.results.provenance``: commit, versions,
  machine, date), each scenario's description, each method configuration's record (capabilities, settings,
  solver versions, ``method_hash``), the state, the durations and the seconds each episode took;
- while running, ``chunks/simulation-*.arrow``: each finished episode, written atomically, so that an
  interrupted run loses at most the episodes in flight.

The directory may be an ``ldbench run`` directory (the closed-loop results then join its report) or a new
one. ``resume=True`` skips every pair whose rows exist with the method's current ``method_hash`` (a changed
method is run again and its old rows are dropped); other pairs may be added to a directory that way.
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

from ldbench.bench import ConfigError
from ldbench.bench.run import results as run_results
from ldbench.bench.run.lock import RunLock
from ldbench.methods import registry

from . import episode as episodes
from .scenarios import DEFAULT_SCENARIOS, Scenario, get_scenario

SIMULATION_FILE = "simulation.parquet"
SIMULATION_JSON = "simulation.json"
CHUNK_PREFIX = "simulation-"
FORMAT = "ldbench-simulation-1"
KEY = ("scenario", "method_key", "method_hash")

# The method configurations `ldbench simulate` runs by default: one per family of the default run, the
# S-inverse also at the share extreme c1 = 1 (arm 1 carries the box) and gradient projection with the
# joint-torque criterion (the one that looks at the arms).
DEFAULT_METHODS = (
    "s-inverse", "s-inverse[c1=1.0]", "pinv", "pinv-weighted[weights=length,length=0.3]",
    "gradient-projection[criterion=torque]", "qp-osqp", "qp-qpsolvers", "s-inverse-qp",
)


@dataclass
class SimulationOutcome:
    run_dir: Path
    frame: pd.DataFrame
    scenarios: list[Scenario]
    methods: list
    durations: dict[str, float]
    failures: list[str]
    ran: int
    skipped: int

    @property
    def ok(self) -> bool:
        return not self.failures


def _arrow_schema() -> pa.Schema:
    return run_results.arrow_schema(episodes.COLUMNS)


def _table(data: dict[str, np.ndarray]) -> pa.Table:
    schema = _arrow_schema()
    return pa.Table.from_arrays([pa.array(data[c], type=schema.field(c).type) for c in episodes.COLUMNS],
                                schema=schema)


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    write(tmp)
    os.replace(tmp, path)


class SimulationDirectory:
    """The closed-loop files of one run directory."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.chunks = self.path / run_results.CHUNKS_DIR

    @property
    def meta_path(self) -> Path:
        return self.path / SIMULATION_JSON

    @property
    def final(self) -> Path:
        return self.path / SIMULATION_FILE

    def exists(self) -> bool:
        return self.meta_path.is_file() or self.final.is_file()

    def chunk_files(self) -> list[Path]:
        if not self.chunks.is_dir():
            return []
        return sorted(self.chunks.glob(f"{CHUNK_PREFIX}*.arrow"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))

    def write_chunk(self, data: dict[str, np.ndarray]) -> Path:
        self.chunks.mkdir(parents=True, exist_ok=True)
        numbers = [int(p.stem.rsplit("-", 1)[1]) for p in self.chunk_files()]
        path = self.chunks / f"{CHUNK_PREFIX}{max(numbers, default=-1) + 1:06d}.arrow"
        table = _table(data)
        _write_atomic(path, lambda tmp: feather.write_feather(table, tmp, compression="uncompressed"))
        return path

    def tables(self, columns: list[str] | None = None) -> list[pa.Table]:
        out = []
        if self.final.is_file():
            out.append(pq.read_table(self.final, columns=columns))
        for p in self.chunk_files():
            out.append(feather.read_table(p, columns=columns, memory_map=False))
        return out

    def done_keys(self) -> set[tuple[str, str, str]]:
        done: set[tuple[str, str, str]] = set()
        for table in self.tables(list(KEY)):
            done.update(zip(*(table.column(k).to_pylist() for k in KEY)))
        return done

    def read_meta(self) -> dict:
        try:
            return json.loads(self.meta_path.read_text())
        except FileNotFoundError:
            return {}
        except json.JSONDecodeError as exc:
            raise ConfigError(f"results directory {str(self.path)!r}: {SIMULATION_JSON} is not valid JSON ({exc})") from None

    def write_meta(self, data: dict) -> None:
        run_results.write_json(self.meta_path, data)

    def combine(self, order: Sequence[tuple[str, str]] = (), current: dict[tuple[str, str], str] | None = None) -> pa.Table:
        """Every row in one table: rows of a (scenario, method_key) whose hash is not the ``current`` one are
        dropped, of the same (scenario, method configuration, step) the last written wins, and rows are
        sorted by ``order`` of (scenario, method_key), then by step."""
        tables = [t.cast(_arrow_schema()) for t in self.tables() if t.num_rows]
        if not tables:
            return _arrow_schema().empty_table()
        table = pa.concat_tables(tables)
        cols = {c: np.asarray(table.column(c).to_pylist(), dtype=object) for c in KEY}
        steps = table.column("step").to_numpy()
        keep = np.ones(table.num_rows, dtype=bool)
        if current:
            keep = np.array([current.get((s, k), h) == h for s, k, h in zip(*(cols[c] for c in KEY))], dtype=bool)
        seen: set[tuple] = set()
        for i in range(table.num_rows - 1, -1, -1):
            if keep[i]:
                k = (cols["scenario"][i], cols["method_key"][i], cols["method_hash"][i], int(steps[i]))
                keep[i] = k not in seen
                seen.add(k)
        rank_of = {k: i for i, k in enumerate(order)}
        rank = np.array([rank_of.get((s, k), len(rank_of)) for s, k in zip(cols["scenario"], cols["method_key"])])
        rows = np.flatnonzero(keep)
        rows = rows[np.lexsort((steps[rows], cols["method_key"][rows].astype(str), cols["scenario"][rows].astype(str),
                                rank[rows]))]
        return table.take(pa.array(rows))

    def finish(self, table: pa.Table) -> None:
        _write_atomic(self.final, lambda tmp: pq.write_table(table, tmp))
        for p in self.chunk_files():
            p.unlink()
        try:
            self.chunks.rmdir()
        except OSError:  # other chunks of an `ldbench run` in the same directory, or none at all
            pass


def load_simulation(run_dir) -> pd.DataFrame | None:
    """The rows of a directory's closed-loop runs (final file and chunks), or None if it has none."""
    sd = SimulationDirectory(run_dir)
    if not sd.final.is_file() and not sd.chunk_files():
        return None
    meta = sd.read_meta()
    order = [(e["scenario"], e["method_key"]) for e in meta.get("episodes", [])]
    current = {(e["scenario"], e["method_key"]): e["method_hash"] for e in meta.get("episodes", [])}
    return sd.combine(order, current or None).to_pandas()


# --- the run ---------------------------------------------------------------------------------------------

def resolve_scenarios(specs: Iterable[str] | None) -> list[Scenario]:
    out: dict[str, Scenario] = {}
    for spec in (list(specs) if specs else DEFAULT_SCENARIOS):
        sc = get_scenario(spec)
        out.setdefault(sc.key, sc)
    return list(out.values())


def resolve_methods(specs: Iterable[str] | None, plugins: Iterable[str] = ()) -> tuple[list, dict[str, tuple[str, int]]]:
    """The method configurations of ``specs`` (grids expanded, duplicates dropped), and for each key the
    string and grid position it came from, so that a worker process can rebuild it."""
    for path in plugins:
        registry.load_plugin(path)
    out: dict[str, object] = {}
    origins: dict[str, tuple[str, int]] = {}
    for spec in (list(specs) if specs else DEFAULT_METHODS):
        for index, m in enumerate(registry.expand(spec)):
            if m.key not in out:
                out[m.key], origins[m.key] = m, (spec, index)
    if not out:
        raise ConfigError("--methods: no method configuration to run")
    return list(out.values()), origins


def _episode_job(scenario_key: str, origin: tuple[str, int], identity: dict, plugins: tuple[str, ...]):
    """One episode in a worker process (the scenario and the method are rebuilt from their strings)."""
    for path in plugins:
        registry.load_plugin(path)
    spec, index = origin
    start = time.perf_counter()
    data = episodes.run_episode(get_scenario(scenario_key), registry.expand(spec)[index], identity)
    return data, time.perf_counter() - start


def new_run_dir(root: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path, k = root / f"{stamp}-simulate", 2
    while path.exists():
        path = root / f"{stamp}-simulate-{k}"
        k += 1
    return path


def simulate(scenarios: Iterable[str] | None = None, methods: Iterable[str] | None = None, out=None, *,
             resume: bool = False, plugins: Iterable[str] = (), jobs: int = 1, progress: bool | None = None,
             note: Callable[[str], None] | None = None, results_root: str | Path = "results") -> SimulationOutcome:
    """Run every (scenario, method configuration) pair into ``out`` (default: a new
    ``results/<date>-<time>-simulate``); see the module docstring. ``jobs`` > 1 runs episodes in that many
    worker processes (each episode itself is serial, and its per-step solve times are then measured
    under the other workers' load)."""
    say = note or (lambda text: print(text, file=sys.stderr))
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs!r} breaks the rule jobs >= 1")
    started = time.perf_counter()
    plugins = tuple(str(p) for p in plugins)
    chosen = resolve_scenarios(scenarios)
    configured, origins = resolve_methods(methods, plugins)
    sd = SimulationDirectory(Path(out) if out is not None else new_run_dir(Path(results_root)))
    sd.path.mkdir(parents=True, exist_ok=True)
    # One writer per run directory, as for `ldbench run` (which may share the directory): taken first.
    with RunLock(sd.path):
        return _simulate(sd, chosen, configured, origins, plugins, resume, jobs, progress, say, started)


def _simulate(sd, chosen, configured, origins, plugins, resume, jobs, progress, say, started) -> SimulationOutcome:
    if sd.exists() and not resume:
        raise ConfigError(f"--out {str(sd.path)!r} holds a closed-loop run already; use --resume or another directory")
    if resume and not sd.exists():
        raise ConfigError(f"--resume: {str(sd.path)!r} holds no closed-loop run to resume")
    hashes = {m.key: run_results.method_hash(m) for m in configured}
    meta = sd.read_meta() if resume else {}
    prov = run_results.provenance()
    meta.setdefault("format", FORMAT)
    meta.setdefault("created", prov["date"])
    records = {e["scenario"] + "\0" + e["method_key"]: e for e in meta.get("episodes", [])}
    for sc in chosen:
        for m in configured:
            records[sc.key + "\0" + m.key] = {"scenario": sc.key, "method_key": m.key, "method_hash": hashes[m.key]}
    scenario_info = dict(meta.get("scenarios", {}))
    scenario_info.update({sc.key: sc.describe() for sc in chosen})
    method_info = dict(meta.get("methods", {}))
    method_info.update({m.key: run_results.method_record(m, hashes[m.key]) for m in configured})
    meta.update({"state": "running", "provenance": prov, "scenarios": scenario_info, "methods": method_info,
                 "episodes": list(records.values()), "plugins": list(plugins)})
    if resume:
        meta["resumed"] = meta.get("resumed", 0) + 1
    sd.write_meta(meta)

    done = sd.done_keys() if resume else set()
    pending = [(sc, m) for sc in chosen for m in configured if (sc.key, m.key, hashes[m.key]) not in done]
    skipped = len(chosen) * len(configured) - len(pending)
    failures: list[str] = []
    seconds: dict[str, dict[str, float]] = dict(meta.get("episode_seconds", {}))
    from tqdm.auto import tqdm

    bar = tqdm(total=sum(sc.times.size for sc, _ in pending), unit="step", dynamic_ncols=True, file=sys.stderr,
               disable={None: None, True: False, False: True}[progress], mininterval=0.5)

    def identity(sc: Scenario, m) -> dict:
        return {"scenario": sc.key, "method": m.name, "method_key": m.key, "method_hash": hashes[m.key],
                "params": run_results.params_json(m)}

    def finished(sc: Scenario, m, data, spent: float) -> None:
        sd.write_chunk(data)
        seconds.setdefault(sc.key, {})[m.key] = round(spent, 3)
        bar.update(sc.times.size)
        if (np.asarray(data["status"]) == "error").any():
            last = np.flatnonzero(np.asarray(data["status"]) == "error")[-1]
            say(f"ldbench: {sc.key} / {m.key}: {data['message'][last]}")

    try:
        if jobs == 1 or len(pending) <= 1:
            for sc, m in pending:
                bar.set_description_str(f"{sc.key} / {m.key}", refresh=False)
                t0 = time.perf_counter()
                finished(sc, m, episodes.run_episode(sc, m, identity(sc, m)), time.perf_counter() - t0)
        else:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(_episode_job, sc.key, origins[m.key], identity(sc, m), plugins): (sc, m)
                           for sc, m in pending}
                for future in as_completed(futures):
                    sc, m = futures[future]
                    try:
                        data, spent = future.result()
                    except Exception as exc:  # noqa: BLE001 - a lost worker loses one episode, not the run
                        failures.append(f"{sc.key} / {m.key}: {type(exc).__name__}: {exc}")
                        say(f"ldbench: episode failed: {failures[-1]}")
                        continue
                    finished(sc, m, data, spent)
    finally:
        bar.close()

    t0 = time.perf_counter()
    order = [(sc.key, m.key) for sc in chosen for m in configured]
    previous = [(e["scenario"], e["method_key"]) for e in meta["episodes"]]
    order += [k for k in previous if k not in set(order)]
    current = {(e["scenario"], e["method_key"]): e["method_hash"] for e in meta["episodes"]}
    table = sd.combine(order, current)
    sd.finish(table)
    durations = {"simulate_s": t0 - started, "combine_s": time.perf_counter() - t0,
                 "total_s": time.perf_counter() - started}
    meta.update({"state": "complete" if not failures else "incomplete", "rows": table.num_rows,
                 "durations": {k: round(v, 3) for k, v in durations.items()}, "failures": failures,
                 "episode_seconds": seconds, "jobs": jobs, "finished": run_results.now()})
    sd.write_meta(meta)
    return SimulationOutcome(sd.path, table.to_pandas(), chosen, configured, durations, failures,
                             len(pending) - len(failures), skipped)
