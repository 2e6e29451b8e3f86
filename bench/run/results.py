"""Results of a run (DESIGN section 7): schema, parquet files, provenance, resume.

A run directory holds

- ``run.json``: the expanded configuration, provenance (git commit and dirty flag, versions of ldbench,
  Python, numpy, scipy, the solvers, Pinocchio, the BLAS, the CPU model, the date), each method's
  ``settings()`` and ``solver_versions()``, the list of files, and the run's state;
- ``solutions.parquet``: one row per (set, instance, method configuration), columns ``SOLUTION_COLUMNS``;
- ``timings.parquet``: one row per (set, method configuration), columns ``TIMING_COLUMNS``;
- ``timing_samples.parquet``: every timed call, one row per (set, method configuration, instance, round),
  columns ``TIMING_SAMPLE_COLUMNS`` (``solve_ns``: that call's time; the per-instance median over rounds is
  what ``solve_us`` summarises);
- ``invariance.parquet``: one row per (set, method configuration, check), columns of ``bench.invariance``;
- while running, ``chunks/``: each finished piece of work as its own Arrow IPC file (``*.arrow``, the same
  schema; several times faster to write than parquet), written atomically (temporary file, then
  ``os.replace``), so a killed run loses at most the chunks in flight. The final files are combined from
  the chunks at the end of the run, and the chunks are then removed.

``--resume`` skips every row whose key ``(set, instance, method_key, method_hash)`` exists (in the final
files or the chunks); rows of a method whose hash changed are dropped when the run is combined.
"""

from __future__ import annotations

import errno
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

from ldbench.bench import ResultsError
from ldbench.bench.grade.invariance import CHECKS as INVARIANCE_CHECKS
from ldbench.bench.grade.invariance import COLUMNS as INVARIANCE_COLUMNS
from ldbench.bench.grade.metrics import METRIC_COLUMNS

from .arrow_io import _ARROW, arrow_schema, parquet_options, text_array  # noqa: F401 - re-exported
from .provenance import (  # noqa: F401 - re-exported: results is where a run's files are described
    PROVENANCE_PACKAGES, git_state, method_hash, method_record, now, params_json, provenance)

RUN_FILE = "run.json"
SOLUTIONS_FILE = "solutions.parquet"
TIMINGS_FILE = "timings.parquet"
INVARIANCE_FILE = "invariance.parquet"
CHUNKS_DIR = "chunks"
TIMING_SAMPLES_FILE = "timing_samples.parquet"
KINDS = {"solutions": SOLUTIONS_FILE, "timings": TIMINGS_FILE, "timing_samples": TIMING_SAMPLES_FILE,
         "invariance": INVARIANCE_FILE}

IDENTITY_COLUMNS: dict[str, str] = {
    "set": "str", "instance": "int64", "name": "str", "family": "str", "sweep": "float64", "t": "float64",
    "method": "str", "params": "str", "method_key": "str", "method_hash": "str",
}
TIMING_METRICS: dict[str, str] = {
    "solve_us": "float64", "solve_us_p95": "float64", "prepare_us": "float64", "batch_ns": "float64",
}
SOLUTION_COLUMNS: dict[str, str] = {
    **IDENTITY_COLUMNS,
    "status": "str", "message": "str",
    **METRIC_COLUMNS,
    **TIMING_METRICS,
    **{f"f{j}": "float64" for j in range(12)},
    **{f"eps{j}": "float64" for j in range(6)},
    "iterations": "float64",
}
TIMING_COLUMNS: dict[str, str] = {
    "set": "str", "method": "str", "method_key": "str", "method_hash": "str", "sample": "int64", "rounds": "int64",
    "solve_us": "float64", "solve_us_p95": "float64", "solve_us_min": "float64", "prepare_us": "float64",
    "batch_ns": "float64", "timer_ns": "float64", "status": "str", "message": "str",
}
TIMING_SAMPLE_COLUMNS: dict[str, str] = {
    "set": "str", "method_key": "str", "method_hash": "str", "instance": "int64", "round": "int64",
    "solve_ns": "float64",
}
SCHEMAS = {"solutions": SOLUTION_COLUMNS, "timings": TIMING_COLUMNS, "timing_samples": TIMING_SAMPLE_COLUMNS,
           "invariance": INVARIANCE_COLUMNS}
ROW_KEY = ("set", "instance", "method_key", "method_hash")
GROUP_KEY = ("set", "method_key", "method_hash")



def conform(frame: pd.DataFrame, kind: str) -> pd.DataFrame:
    """``frame`` with exactly the columns of ``kind`` in order and their dtypes (missing float columns NaN)."""
    columns = SCHEMAS[kind]
    out = {}
    n = len(frame)
    for name, dtype in columns.items():
        if name in frame:
            col = frame[name]
        elif dtype == "float64":
            col = pd.Series(np.full(n, np.nan), index=frame.index)
        else:
            raise ValueError(f"{kind}: column {name!r} is missing")
        if dtype == "str":
            col = col.astype(object).where(col.notna(), "").astype(str)
        else:
            col = col.astype(dtype)
        out[name] = col.to_numpy()
    return pd.DataFrame(out)


def table_of(data: pd.DataFrame | dict[str, np.ndarray], kind: str) -> pa.Table:
    """An arrow table with the schema of ``kind`` from a DataFrame or a dict of equal-length arrays (missing
    float columns are NaN)."""
    if isinstance(data, pd.DataFrame):
        return pa.Table.from_pandas(conform(data, kind), schema=arrow_schema(SCHEMAS[kind]), preserve_index=False)
    columns = SCHEMAS[kind]
    n = len(next(iter(data.values()))) if data else 0
    arrays = []
    for name, dtype in columns.items():
        if name in data:
            values = data[name]
        elif dtype == "float64":
            values = np.full(n, np.nan)
        else:
            raise ValueError(f"{kind}: column {name!r} is missing")
        arrays.append(text_array(values, n) if dtype == "str" else pa.array(values, type=_ARROW[dtype]))
    return pa.Table.from_arrays(arrays, schema=arrow_schema(columns))


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    write(tmp)
    os.replace(tmp, path)


def write_parquet(path: Path, frame: pd.DataFrame | dict[str, np.ndarray], kind: str) -> None:
    """Write ``frame`` (a DataFrame or a dict of columns, conformed to the schema of ``kind``) atomically."""
    table = table_of(frame, kind)
    _write_atomic(Path(path), lambda tmp: pq.write_table(table, tmp, **parquet_options(table.schema)))


def write_json(path: Path, data: dict) -> None:
    text = json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n"
    _write_atomic(Path(path), lambda tmp: tmp.write_text(text))


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return repr(value)


# --- the run directory ---------------------------------------------------------------------------------------

class RunDirectory:
    """The files of one run; chunks are numbered on from the largest existing number, and a chunk never
    replaces another (it is published under a name no file has). A chunk that cannot be read is
    *damaged*: it is skipped (and listed in ``damaged``) by every reader, so its rows count as not done; a
    final file or ``run.json`` that cannot be read raises ``ResultsError`` naming it. Failed writes raise
    ``ResultsError`` too (a read-only directory, a full disk), after removing their temporary file."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.chunks = self.path / CHUNKS_DIR
        self._next = None
        self.damaged: dict[Path, str] = {}  # damaged chunk -> what is wrong with it

    # --- errors --------------------------------------------------------------------------------------
    def _where(self, path: Path | None = None) -> str:
        if path is None:
            return f"results directory {str(self.path)!r}"
        try:
            shown = path.relative_to(self.path)
        except ValueError:
            shown = path
        return f"results directory {str(self.path)!r}: {shown}"

    def write_failed(self, path: Path, exc: OSError) -> ResultsError:
        why = exc.strerror or str(exc)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            advice = "free space, then finish the run with ldbench run --resume"
        elif exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            advice = "the directory is not writable; use another --out, or make it writable and resume"
        else:
            advice = "finish the run with ldbench run --resume once the cause is fixed"
        return ResultsError(f"{self._where(path)}: cannot be written ({why}); everything written before is kept; "
                            f"{advice}")

    def _write_atomic(self, path: Path, write) -> None:
        tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
        try:
            write(tmp)
            os.replace(tmp, path)
        except OSError as exc:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            raise self.write_failed(path, exc) from None

    # --- the directory ------------------------------------------------------------------------------
    def check_chunks_dir(self) -> None:
        if self.chunks.exists() and not self.chunks.is_dir():
            raise ResultsError(f"{self._where(self.chunks)} is a file, not a directory; the run keeps its "
                               f"finished pieces of work there (move the file away)")

    def create(self) -> None:
        self.check_chunks_dir()
        try:
            self.chunks.mkdir(parents=True, exist_ok=True)
            for tmp in self.chunks.glob(".tmp-*"):  # a write interrupted by a kill
                tmp.unlink()
        except OSError as exc:
            raise self.write_failed(self.chunks, exc) from None

    def chunk_files(self, kind: str) -> list[Path]:
        self.check_chunks_dir()
        if not self.chunks.is_dir():
            return []
        found = []
        for p in self.chunks.glob(f"{kind}-*.arrow"):
            number = p.stem.rsplit("-", 1)[1]
            if number.isdigit() and p not in self.damaged:
                found.append((int(number), p))
        return [p for _, p in sorted(found)]

    def _number(self) -> int:
        if self._next is None:
            numbers = [int(n) for n in (p.stem.rsplit("-", 1)[-1] for p in self.chunks.glob("*-*.arrow")) if n.isdigit()]
            self._next = max(numbers, default=-1) + 1
        n = self._next
        self._next += 1
        return n

    def write_chunk(self, kind: str, frame: pd.DataFrame | dict[str, np.ndarray] | pa.Table) -> Path:
        """Publish a chunk of ``kind`` (an arrow table of the kind's schema as it is, else conformed to it)."""
        table = frame if isinstance(frame, pa.Table) and frame.schema.equals(arrow_schema(SCHEMAS[kind])) \
            else table_of(frame, kind)
        tmp = self.chunks / f".tmp-{os.getpid()}-{kind}.arrow"
        try:
            feather.write_feather(table, tmp, compression="uncompressed")
            while True:  # publish under a new name: a link fails where the name is taken, a rename would not
                path = self.chunks / f"{kind}-{self._number():06d}.arrow"
                try:
                    os.link(tmp, path)
                    break
                except FileExistsError:
                    continue
            tmp.unlink()
        except OSError as exc:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            raise self.write_failed(self.chunks / f"{kind}-*.arrow", exc) from None
        return path

    def read_run(self) -> dict[str, Any]:
        path = self.path / RUN_FILE
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ResultsError(f"{self._where()}: no {RUN_FILE}; not an ldbench run") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ResultsError(f"{self._where(path)} is damaged: not valid JSON ({exc})") from None
        except OSError as exc:
            raise ResultsError(f"{self._where(path)} cannot be read ({exc.strerror or exc})") from None
        if not isinstance(data, dict):
            raise ResultsError(f"{self._where(path)} is damaged: a JSON {type(data).__name__}, not an object")
        return data

    def write_run(self, data: dict[str, Any]) -> None:
        text = json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n"
        self._write_atomic(self.path / RUN_FILE, lambda tmp: tmp.write_text(text))

    def paths(self, kind: str) -> list[Path]:
        """The final file (if any) and every readable chunk of ``kind``, in the order they were written."""
        final = self.path / KINDS[kind]
        return ([final] if final.exists() else []) + self.chunk_files(kind)

    def read(self, path: Path, columns: list[str] | None = None, schema: pa.Schema | None = None) -> pa.Table | None:
        """A final file (parquet) or a chunk (Arrow IPC). A damaged chunk gives None (and is recorded in
        ``damaged``); a damaged final file raises ``ResultsError``."""
        try:
            if path.suffix == ".arrow":
                table = feather.read_table(path, columns=columns, memory_map=False)
                return table.cast(schema) if schema is not None else table
            return pq.read_table(path, columns=columns, schema=schema)
        except (pa.ArrowException, OSError, ValueError, KeyError, TypeError) as exc:
            why = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
            if path.suffix == ".arrow" and path.parent == self.chunks:
                self.damaged[path] = why
                return None
            raise ResultsError(f"{self._where(path)} is damaged ({why}); move it away (ldbench run --resume then "
                               f"solves its rows again)") from None

    def _tables(self, kind: str, columns: list[str] | None = None, schema: pa.Schema | None = None) -> list[pa.Table]:
        tables = [self.read(p, columns, schema) for p in self.paths(kind)]
        return [t for t in tables if t is not None]

    def set_aside_damaged(self) -> list[str]:
        """Rename every damaged chunk found so far to ``*.damaged`` (so that later runs skip it without reading
        it); returns one line per chunk."""
        lines = []
        for path, why in sorted(self.damaged.items()):
            if path.exists():
                try:
                    path.rename(path.with_name(path.name + ".damaged"))
                except OSError as exc:
                    raise self.write_failed(path, exc) from None
            lines.append(f"{self._where(path)} is damaged ({why}); skipped, its rows are solved again")
        return lines

    def frames(self, kind: str, columns: list[str] | None = None) -> list[pd.DataFrame]:
        return [t.to_pandas() for t in self._tables(kind, columns)]

    def done_keys(self, kind: str) -> set[tuple]:
        key = list(ROW_KEY if kind == "solutions" else GROUP_KEY)
        schema = arrow_schema({k: SCHEMAS[kind][k] for k in key})
        done: set[tuple] = set()
        for table in self._tables(kind, key, schema):
            done.update(zip(*(table.column(k).to_pylist() for k in key)))
        return done

    def keys_with_status(self, status: str) -> set[tuple[str, str]]:
        """(set, method_key) of every solution row written so far with ``status``."""
        found: set[tuple[str, str]] = set()
        cols = ["set", "method_key", "status"]
        for table in self._tables("solutions", cols, arrow_schema({c: "str" for c in cols})):
            for s, k, st in zip(*(table.column(c).to_pylist() for c in cols)):
                if st == status:
                    found.add((s, k))
        return found

    def combine_table(self, kind: str, current: dict[tuple[str, str], str] | None = None,
                      order: Iterable[tuple[str, str]] = ()) -> pa.Table:
        """Every row of ``kind`` in one arrow table: rows of a (set, method_key) whose hash is not the
        ``current`` one are dropped, of rows with the same key the last written is kept, and rows are sorted
        by ``order`` of (set, method_key), then by instance (solutions) or check (invariance)."""
        schema = arrow_schema(SCHEMAS[kind])
        tables = [t for t in self._tables(kind, schema=schema) if t.num_rows]
        if not tables:
            return schema.empty_table()
        table = pa.concat_tables(tables)
        sets = np.asarray(table.column("set").to_pylist(), dtype=object)
        keys = np.asarray(table.column("method_key").to_pylist(), dtype=object)
        hashes = np.asarray(table.column("method_hash").to_pylist(), dtype=object)
        keep = np.ones(table.num_rows, dtype=bool)
        if current is not None:
            keep = np.array([current.get(k) == h for k, h in zip(zip(sets, keys), hashes)], dtype=bool)
        # the row's place within its (set, method configuration): part of its key and of the order
        if kind == "solutions":
            within = [table.column("instance").to_numpy()]
        elif kind == "timing_samples":
            within = [table.column("instance").to_numpy(), table.column("round").to_numpy()]
        elif kind == "invariance":
            checks = {c: i for i, c in enumerate(INVARIANCE_CHECKS)}
            within = [np.array([checks.get(c, len(checks)) for c in table.column("check").to_pylist()])]
        else:
            within = []
        rank_of = {k: i for i, k in enumerate(order)}
        rank = np.array([rank_of.get(k, len(rank_of)) for k in zip(sets, keys)], dtype=np.int64)
        # the last written row of each key wins: walk the rows backwards and keep first sightings
        seen: set[tuple] = set()
        for i in range(table.num_rows - 1, -1, -1):
            if keep[i]:
                k = (sets[i], keys[i], hashes[i], *(w[i] for w in within))
                if k in seen:
                    keep[i] = False
                else:
                    seen.add(k)
        rows = np.flatnonzero(keep)
        rows = rows[np.lexsort((*(w[rows] for w in reversed(within)), rank[rows]))]
        return table.take(pa.array(rows))

    def combine(self, kind: str, current: dict[tuple[str, str], str] | None = None,
                order: Iterable[tuple[str, str]] = ()) -> pd.DataFrame:
        """``combine_table`` as a DataFrame."""
        return self.combine_table(kind, current, order).to_pandas()

    def finish(self, kind: str, data: pa.Table | pd.DataFrame) -> None:
        """Write the final file of ``kind`` (atomically)."""
        table = data if isinstance(data, pa.Table) else table_of(data, kind)
        options = parquet_options(table.schema)
        self._write_atomic(self.path / KINDS[kind], lambda tmp: pq.write_table(table, tmp, **options))

    def remove_chunks(self) -> None:
        """Remove the chunks (and chunks set aside as damaged) once the final files hold every row."""
        for kind in KINDS:
            for p in self.chunk_files(kind):
                p.unlink()
        for p in self.chunks.glob("*.arrow.damaged"):
            p.unlink()
        for name in (".inflight", ".inflight.json", ".inflight-suspects.json"):  # the serial executor's record
            (self.chunks / name).unlink(missing_ok=True)
        try:
            self.chunks.rmdir()
        except OSError:
            pass


def merge_timings(solutions: pa.Table | pd.DataFrame, timings: pd.DataFrame) -> pa.Table:
    """``solutions`` with the timing columns of its (set, method configuration) filled in from ``timings``."""
    table = solutions if isinstance(solutions, pa.Table) else table_of(solutions, "solutions")
    lookup = {}
    for row in timings.itertuples(index=False):
        lookup[(row.set, row.method_key, row.method_hash)] = tuple(getattr(row, c) for c in TIMING_METRICS)
    keys = zip(table.column("set").to_pylist(), table.column("method_key").to_pylist(),
               table.column("method_hash").to_pylist())
    nan = (np.nan,) * len(TIMING_METRICS)
    values = np.array([lookup.get(k, nan) for k in keys], dtype=float).reshape(table.num_rows, len(TIMING_METRICS))
    for j, name in enumerate(TIMING_METRICS):
        table = table.set_column(table.schema.get_field_index(name), name, pa.array(values[:, j], type=pa.float64()))
    return table


# --- reading a run -------------------------------------------------------------------------------------------

@dataclass
class RunResults:
    """A finished (or interrupted) run: ``run`` is run.json; the frames follow the schemas of this module.
    ``solutions`` is read from ``solutions.parquet`` when first used, if it was not given (a large run's
    rows stay on disk until a caller asks for them)."""

    path: Path
    run: dict[str, Any]
    _solutions: pd.DataFrame | None
    timings: pd.DataFrame
    invariance: pd.DataFrame = field(default_factory=pd.DataFrame)
    timing_samples: pd.DataFrame = field(default_factory=pd.DataFrame)
    damaged: list[str] = field(default_factory=list)  # one line per damaged chunk that was skipped
    rows: int | None = None  # the number of solution rows, known without reading them

    @property
    def solutions(self) -> pd.DataFrame:
        if self._solutions is None:
            self._solutions = pq.read_table(self.path / SOLUTIONS_FILE).to_pandas()
        return self._solutions

    @property
    def complete(self) -> bool:
        return self.run.get("state") == "complete"


def planned(run: dict[str, Any], where: str) -> list[tuple[str, str, str]]:
    """(set, method_key, method_hash) of every planned configuration of run.json; ``ResultsError`` naming
    ``where`` when the plan is not what ``ldbench run`` writes."""
    plan = run.get("plan", [])
    if not isinstance(plan, list):
        raise ResultsError(f"{where} is damaged: 'plan' is a {type(plan).__name__}, not a list")
    out = []
    for i, m in enumerate(plan):
        if not isinstance(m, dict) or not all(isinstance(m.get(k), str) for k in ("set", "key", "method_hash")):
            raise ResultsError(f"{where} is damaged: plan entry {i} lacks one of set, key, method_hash")
        out.append((m["set"], m["key"], m["method_hash"]))
    return out


def load(run_dir, columns: list[str] | None = None) -> RunResults:
    """Read a run directory. An interrupted run (no final files yet) is read from its chunks; damaged chunks
    are skipped and listed in ``damaged``. ``columns``: read only these solution columns of a finished run
    (the report and ``compare`` need neither the messages nor the eps columns)."""
    rd = RunDirectory(run_dir)
    if not rd.path.is_dir():
        raise ResultsError(f"results directory {str(rd.path)!r}: does not exist")
    run = rd.read_run()
    entries = planned(run, f"results directory {str(rd.path)!r}: {RUN_FILE}")
    current = {(s, k): h for s, k, h in entries} or None
    order = [(s, k) for s, k, _ in entries]
    frames = {}
    final = rd.path / SOLUTIONS_FILE
    for kind in KINDS:
        if kind == "solutions" and columns is not None and final.exists() and not rd.chunk_files(kind):
            try:  # a finished run: its final file is combined already
                frames[kind] = pq.read_table(final, columns=[c for c in SOLUTION_COLUMNS if c in columns]).to_pandas()
            except (pa.ArrowException, OSError) as exc:
                raise ResultsError(f"{rd._where(final)} is damaged ({type(exc).__name__}: {exc}); move it away "
                                   f"(ldbench run --resume then solves its rows again)") from None
            continue
        frames[kind] = rd.combine(kind, current, order)
    damaged = [f"results directory {str(rd.path)!r}: {p.relative_to(rd.path)} is damaged ({why}); skipped"
               for p, why in sorted(rd.damaged.items())]
    return RunResults(rd.path, run, frames["solutions"], frames["timings"], frames["invariance"],
                      frames["timing_samples"], damaged)
