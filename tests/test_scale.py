"""``ldbench scale``: each size runs end to end in a fresh process, and the table has every phase of it."""

import json

import pytest

from ldbench.bench.cli import main
from ldbench.bench.cli.scale import PHASES, PIECE, ROW_PARTS, WORKER_PARTS, piece_size


def test_a_scale_run_prints_every_phase_with_its_time_per_instance_and_peak_memory(tmp_path, capsys):
    out = tmp_path / "scale.json"
    assert main(["scale", "--sizes", "300", "--per-call", "", "--jobs", "2", "--json", str(out),
                 "--workdir", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    (result,) = json.loads(out.read_text())
    assert result["complete"] and result["rows"] == 3 * 300
    assert set(result["seconds"]) == {*PHASES, *WORKER_PARTS, *ROW_PARTS}
    for phase in ("workers", "accuracy", "combine"):
        assert result["seconds"][phase] > 0 and result["peak_mb"][phase] > 0
    for part in (*WORKER_PARTS, *ROW_PARTS):  # a pool of workers built the pieces and their reference
        assert 0 < result["seconds"][part] < result["seconds"]["accuracy"] * 2
    assert set(result["per_method"]) == {"s-inverse", "pinv", "s-inverse-qp"}
    assert all(v["method_us_per_row"] > 0 and v["harness_us_per_row"] > 0 for v in result["per_method"].values())
    lines = [line for line in table.splitlines() if line.startswith("3e2")][:len(PHASES) + len(WORKER_PARTS)
                                                                          + len(ROW_PARTS) + 1]
    assert [line.split("  ")[0] for line in lines] and len(lines) == len(PHASES) + len(WORKER_PARTS) + len(ROW_PARTS) + 1
    assert all(phase in table for phase in (*PHASES, *WORKER_PARTS, *ROW_PARTS, "total"))
    assert not list(tmp_path.glob("ldbench-scale-*"))  # the runs were written to a temporary directory, removed


def test_pieces_are_at_most_the_piece_size_and_give_every_worker_four():
    assert piece_size(10**6, 2) == PIECE
    assert piece_size(10_000, 2) == 1250
    assert piece_size(3, 2) == 1


@pytest.mark.parametrize("argv, field", [(["--sizes", "0"], "--sizes 0"), (["--cap", "0"], "--cap 0"),
                                         (["--chunk-size", "0"], "--chunk-size 0")])
def test_bad_options_give_one_line_and_exit_2(argv, field, capsys):
    assert main(["scale", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "rule" in err[0]
