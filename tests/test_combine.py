"""The streamed combine of solutions (``bench.run.combine``) writes what the in-memory combine writes."""

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from ldbench.bench.run import combine, results


def _frame(set_name: str, key: str, hash_: str, instances, value: float) -> dict:
    n = len(instances)
    out = {}
    for name, kind in results.SOLUTION_COLUMNS.items():
        if kind == "str":
            out[name] = np.full(n, f"{name}-{value}", dtype=object)
        elif kind == "bool":
            out[name] = np.arange(n) % 2 == 0
        elif kind == "int64":
            out[name] = np.zeros(n, dtype=np.int64)
        else:
            out[name] = np.full(n, value) + np.arange(n)
    out.update(set=np.full(n, set_name, dtype=object), method_key=np.full(n, key, dtype=object),
               method_hash=np.full(n, hash_, dtype=object), instance=np.asarray(instances, dtype=np.int64))
    return out


@pytest.mark.parametrize("buffer_rows", [3, 65_536])
def test_streamed_combine_equals_the_in_memory_combine(tmp_path, monkeypatch, buffer_rows):
    monkeypatch.setattr(combine, "BUFFER_ROWS", buffer_rows)
    rd = results.RunDirectory(tmp_path)
    rd.create()
    rd.write_chunk("solutions", _frame("b", "m2", "h", [4, 5, 6], 1.0))      # written before the piece before it
    rd.write_chunk("solutions", _frame("b", "m2", "h", [1, 3, 2], 2.0))      # unsorted within a piece
    rd.write_chunk("solutions", _frame("a", "m1", "old", [0, 1], 3.0))        # a stale hash: dropped
    rd.write_chunk("solutions", _frame("a", "m1", "h", [0, 1, 2], 4.0))
    rd.write_chunk("solutions", _frame("a", "m1", "h", [1, 2], 5.0))          # resumed: overlaps, last wins
    rd.write_chunk("solutions", _frame("a", "m3", "h", [7], 6.0))             # not in the plan: dropped
    current = {("a", "m1"): "h", ("b", "m2"): "h"}
    order = [("a", "m1"), ("b", "m2")]
    timings = pd.DataFrame([{"set": "b", "method_key": "m2", "method_hash": "h", "solve_us": 2.5,
                             "solve_us_p95": 3.0, "prepare_us": 1.0, "batch_ns": 40.0}])
    want = results.merge_timings(rd.combine_table("solutions", current, order), timings).to_pandas()
    rows = combine.write_solutions(rd, current, order, timings)
    got = pq.read_table(tmp_path / results.SOLUTIONS_FILE).to_pandas()
    assert rows == len(want) == 9
    pd.testing.assert_frame_equal(got, want)
    assert list(zip(got.set, got.instance)) == [("a", 0), ("a", 1), ("a", 2)] + [("b", i) for i in range(1, 7)]
    assert (got.loc[got.set == "a", "f0"].to_numpy() == [4.0, 5.0, 6.0]).all()  # 4 + 0, then 5 + 0, 5 + 1
    if buffer_rows == 3:  # written in row groups of the buffer, not as one table
        assert pq.ParquetFile(tmp_path / results.SOLUTIONS_FILE).num_row_groups >= 3


def test_streamed_combine_reads_a_final_file_with_new_chunks(tmp_path):
    rd = results.RunDirectory(tmp_path)
    rd.create()
    rd.write_chunk("solutions", _frame("a", "m1", "h", [0, 1], 1.0))
    current, order = {("a", "m1"): "h"}, [("a", "m1")]
    combine.write_solutions(rd, current, order, pd.DataFrame())
    rd.remove_chunks()
    rd.create()
    rd.write_chunk("solutions", _frame("a", "m1", "h", [2, 1], 7.0))  # a later run adds and replaces rows
    want = results.merge_timings(rd.combine_table("solutions", current, order), pd.DataFrame(columns=["set"])).to_pandas()
    assert combine.write_solutions(rd, current, order, pd.DataFrame()) == 3
    got = pq.read_table(tmp_path / results.SOLUTIONS_FILE).to_pandas()
    pd.testing.assert_frame_equal(got, want)
    assert got.f0.tolist() == [1.0, 8.0, 7.0]


def test_chunks_of_consecutive_instances_are_planned_as_ranges_and_combine_the_same(tmp_path):
    """The usual chunk (one configuration, consecutive instances) is planned without an array per row; the
    rows come out as the in-memory combine gives them, also where two such chunks overlap (last wins)."""
    rd = results.RunDirectory(tmp_path)
    rd.create()
    rd.write_chunk("solutions", _frame("a", "m1", "h", [3, 4], 1.0))
    rd.write_chunk("solutions", _frame("a", "m1", "h", [0, 1, 2], 2.0))
    rd.write_chunk("solutions", _frame("b", "m2", "h", [0, 1, 2], 3.0))
    rd.write_chunk("solutions", _frame("b", "m2", "h", [1, 2, 3], 4.0))     # resumed: overlaps the one before
    groups = combine._groups(rd, rd.paths("solutions"))
    assert all(isinstance(p.instances, range) and isinstance(p.rows, range) for g in groups.values() for p in g.pieces)
    assert [list(k) for k in combine._kept(groups[("a", "m1", "h")])] == [[0, 1], [0, 1, 2]]
    assert [list(k) for k in combine._kept(groups[("b", "m2", "h")])] == [[0], [0, 1, 2]]
    current, order = {("a", "m1"): "h", ("b", "m2"): "h"}, [("a", "m1"), ("b", "m2")]
    want = rd.combine_table("solutions", current, order).to_pandas()
    assert combine.write_solutions(rd, current, order, pd.DataFrame()) == len(want) == 9
    got = pq.read_table(tmp_path / results.SOLUTIONS_FILE).to_pandas()
    timing = list(results.TIMING_METRICS)  # no timing rows: NaN in the combined file
    pd.testing.assert_frame_equal(got.drop(columns=timing), want.drop(columns=timing))
    assert got[timing].isna().all().all()
    assert got.loc[got.set == "b", "f0"].tolist() == [3.0, 4.0, 5.0, 6.0]  # row 0 of the first, then the second
