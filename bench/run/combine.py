"""The solutions of a run streamed into ``solutions.parquet`` (DESIGN section 7), one (set, method
configuration) at a time and, within one, one chunk at a time, so that the memory the combine step needs
is bounded by the largest chunk (plus a write buffer of ``BUFFER_ROWS`` rows), not by the run.

The rules are those of ``RunDirectory.combine_table``: rows of a (set, method_key) whose hash is not the
current one are dropped, of rows with the same key the last written wins, and rows are ordered by the run's
plan, then by instance. Only the key columns of every chunk are read to plan the combine (a chunk of one
configuration's consecutive instances, the usual chunk, is kept as two ranges); where a method's
chunks overlap in instances (a resumed run wrote some rows twice), that configuration's rows are gathered
and sorted in memory, which is still bounded by one configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from . import results

BUFFER_ROWS = 65_536  # rows per parquet row group written (and at most buffered before a write)
KEY = ("set", "method_key", "method_hash")


@dataclass
class _Piece:
    """The rows of one group in one source: a ``range`` where they are all of the source's rows, of
    consecutive instances (a chunk of one piece of work), so that planning holds nothing per row there."""

    source: int                   # index into the list of sources
    rows: np.ndarray | range      # row positions of this group in the source
    instances: np.ndarray | range

    def span(self, k) -> tuple[int, int]:
        """The least and the greatest instance of the rows at positions ``k``."""
        if isinstance(self.instances, range) and isinstance(k, range) and k == range(len(self.instances)):
            return self.instances.start, self.instances.stop - 1
        chosen = np.asarray(self.instances)[np.asarray(k)]
        return int(chosen.min()), int(chosen.max())


@dataclass
class _Group:
    key: tuple[str, str, str]
    pieces: list[_Piece] = field(default_factory=list)


def _groups(rd: results.RunDirectory, sources: list[Path]) -> dict[tuple, _Group]:
    """Every (set, method_key, method_hash) of the sources, with the rows and instances of each piece, in the
    order they were written."""
    schema = results.arrow_schema({"set": "str", "method_key": "str", "method_hash": "str", "instance": "int64"})
    groups: dict[tuple, _Group] = {}
    for s, path in enumerate(sources):
        table = rd.read(path, list(schema.names), schema)
        if table is None or not table.num_rows:
            continue
        codes, uniques = [], []
        for name in KEY:
            encoded = pc.dictionary_encode(table.column(name)).combine_chunks()
            codes.append(encoded.indices.to_numpy(zero_copy_only=False).astype(np.int64))
            uniques.append(encoded.dictionary.to_pylist())
        sizes = [len(u) for u in uniques]
        combined = (codes[0] * sizes[1] + codes[1]) * sizes[2] + codes[2]
        instances = table.column("instance").to_numpy()
        if sizes == [1, 1, 1] and len(instances) and np.array_equal(
                instances, np.arange(instances[0], instances[0] + len(instances))):
            key = (uniques[0][0], uniques[1][0], uniques[2][0])
            first = int(instances[0])
            groups.setdefault(key, _Group(key)).pieces.append(
                _Piece(s, range(len(instances)), range(first, first + len(instances))))
            continue
        order = np.argsort(combined, kind="stable")
        values, starts = np.unique(combined[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for value, a, b in sorted(zip(values, starts, ends), key=lambda t: order[t[1]]):
            i2 = int(value % sizes[2])
            i1 = int((value // sizes[2]) % sizes[1])
            i0 = int(value // (sizes[2] * sizes[1]))
            key = (uniques[0][i0], uniques[1][i1], uniques[2][i2])
            rows = np.sort(order[a:b])
            groups.setdefault(key, _Group(key)).pieces.append(_Piece(s, rows, instances[rows]))
    return groups


def _kept(group: _Group) -> list[np.ndarray | range]:
    """Per piece, the positions (into piece.rows) of the rows that are the last written of their instance."""
    if all(isinstance(p.instances, range) for p in group.pieces):
        spans = sorted((p.instances.start, p.instances.stop) for p in group.pieces if len(p.instances))
        if all(a[1] <= b[0] for a, b in zip(spans, spans[1:])):  # no instance written twice: every row stays
            return [range(len(p.instances)) for p in group.pieces]
    every = np.concatenate([np.asarray(p.instances) for p in group.pieces])
    _, last_reversed = np.unique(every[::-1], return_index=True)
    last = np.zeros(len(every), dtype=bool)
    last[len(every) - 1 - last_reversed] = True
    out, at = [], 0
    for p in group.pieces:
        out.append(np.flatnonzero(last[at:at + len(p.instances)]))
        at += len(p.instances)
    return out


class _Reader:
    """The rows of a source, read whole once for a chunk (the last chunk read is kept) and by group for a
    final parquet file."""

    def __init__(self, rd: results.RunDirectory, sources: list[Path], schema: pa.Schema) -> None:
        self.rd, self.sources, self.schema = rd, sources, schema
        self._cached: tuple[int, pa.Table] | None = None

    def rows(self, piece: _Piece, key: tuple, take: np.ndarray) -> pa.Table:
        path = self.sources[piece.source]
        if path.suffix == ".arrow":
            if self._cached is None or self._cached[0] != piece.source:
                self._cached = (piece.source, self.rd.read(path, None, self.schema))
            table = self._cached[1]
            if (isinstance(piece.rows, range) and isinstance(take, range) and take == range(len(piece.rows))
                    and len(piece.rows) == table.num_rows):
                return table
            return table.take(pa.array(np.asarray(piece.rows)[np.asarray(take)]))
        filters = [(name, "=", value) for name, value in zip(KEY, key)]
        table = pq.read_table(path, schema=self.schema, filters=filters)
        # the filtered rows keep their order within the file: piece.rows is increasing
        return table.take(pa.array(np.asarray(take)))


def write_solutions(rd: results.RunDirectory, current: dict[tuple[str, str], str] | None,
                    order: Iterable[tuple[str, str]], timings: pd.DataFrame) -> int:
    """Combine the solutions of ``rd`` into its final ``solutions.parquet`` (atomically), with the timing
    columns of ``timings`` filled in per (set, method configuration); returns the number of rows."""
    schema = results.arrow_schema(results.SCHEMAS["solutions"])
    sources = rd.paths("solutions")
    groups = _groups(rd, sources)
    rank = {k: i for i, k in enumerate(order)}
    chosen = [g for g in groups.values() if current is None or current.get(g.key[:2]) == g.key[2]]
    chosen.sort(key=lambda g: rank.get(g.key[:2], len(rank)))  # stable: unplanned ones as first written
    lookup = {(r.set, r.method_key, r.method_hash): tuple(getattr(r, c) for c in results.TIMING_METRICS)
              for r in timings.itertuples(index=False)} if len(timings) else {}
    reader = _Reader(rd, sources, schema)
    count = [0]

    def write(tmp: Path) -> None:
        with pq.ParquetWriter(tmp, schema, **results.parquet_options(schema)) as writer:
            buffer: list[pa.Table] = []
            buffered = 0

            def flush() -> None:
                nonlocal buffer, buffered
                if buffer:
                    writer.write_table(pa.concat_tables(buffer), row_group_size=BUFFER_ROWS)
                    count[0] += buffered
                buffer, buffered = [], 0

            for group in chosen:
                timing = lookup.get(group.key, (np.nan,) * len(results.TIMING_METRICS))
                kept = _kept(group)
                spans = [(*p.span(k), i) for i, (p, k) in enumerate(zip(group.pieces, kept)) if len(k)]
                spans.sort()
                disjoint = all(a[1] < b[0] for a, b in zip(spans, spans[1:]))
                if disjoint:
                    parts = []
                    for _, _, i in spans:
                        p, k = group.pieces[i], kept[i]
                        if not (isinstance(k, range) and isinstance(p.instances, range)):  # else in order already
                            k = np.asarray(k)[np.argsort(np.asarray(p.instances)[np.asarray(k)], kind="stable")]
                        parts.append((p, k))
                else:  # overlapping pieces: this configuration's rows sorted together
                    parts = [(p, k) for p, k in zip(group.pieces, kept) if len(k)]
                tables = []
                for p, k in parts:
                    t = _with_timing(reader.rows(p, group.key, k), timing)
                    if disjoint:
                        buffer.append(t)
                        buffered += t.num_rows
                        if buffered >= BUFFER_ROWS:
                            flush()
                    else:
                        tables.append(t)
                if not disjoint:
                    t = pa.concat_tables(tables)
                    t = t.take(pc.sort_indices(t.column("instance")))
                    buffer.append(t)
                    buffered += t.num_rows
                    flush()
            flush()

    rd._write_atomic(rd.path / results.SOLUTIONS_FILE, write)
    return count[0]


def _with_timing(table: pa.Table, timing: tuple) -> pa.Table:
    n = table.num_rows
    for name, value in zip(results.TIMING_METRICS, timing):
        table = table.set_column(table.schema.get_field_index(name), name,
                                 pa.array(np.full(n, value, dtype=float), type=pa.float64()))
    return table
