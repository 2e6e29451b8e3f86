"""``ldbench run`` and ``ldbench export``: bad input is one line on stderr and exit 2; a tiny run prints a summary."""

import contextlib
import io
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ldbench import methods, problems
from ldbench.bench import cli
from ldbench.bench.cli import export as export_cli

PLUGIN = textwrap.dedent('''
    import numpy as np
    from ldbench.methods import Method, Solution

    class Pinv(Method):
        name = "cli-pinv"
        summary = "f = pinv(L) Y"

        def solve(self, p):
            return Solution(np.linalg.pinv(p.L) @ p.Y)
''')


def ldbench(*args):
    """``ldbench ARGS`` in this process: (returncode, stdout, stderr) like a subprocess."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(list(args))
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def test_the_console_command_exits_2_with_one_line():
    r = subprocess.run([sys.executable, "-m", "ldbench.bench.cli", "run", "--sets", "planets"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "planets" in r.stderr


def one_line_exit_2(r, *words):
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for w in words:
        assert w in lines[0]
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    path = tmp_path_factory.mktemp("plugin") / "cli_plugin.py"
    path.write_text(PLUGIN)
    yield str(path)
    methods.registry.unload_plugin(path)  # the test method must not leak into other test modules


def write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


@pytest.mark.parametrize("text, words", [
    ("sets = [beam\n", ["not valid TOML"]),
    ('unknown_key = 1\n[[matrix]]\nmethods = ["pinv"]\n', ["unknown_key", "accepted keys"]),
    ('chunk_size = 0\n[[matrix]]\nmethods = ["pinv"]\n', ["chunk_size", "0", ">= 1"]),
    ('[timing]\nrounds = "many"\n[[matrix]]\nmethods = ["pinv"]\n', ["timing.rounds", "many"]),
    ('sets = ["beam"]\n', ["matrix"]),
    ('sets = ["planets"]\n[[matrix]]\nmethods = ["pinv"]\n', ["planets", "unknown"]),
    ('[[matrix]]\nsets = ["moons"]\nmethods = ["pinv"]\n', ["moons", "unknown"]),
    ('[options.random]\nsize = "big"\n[[matrix]]\nmethods = ["pinv"]\n', ["size", "big"]),
])
def test_bad_config_files(tmp_path, text, words):
    one_line_exit_2(ldbench("run", "--config", write(tmp_path, text), "--out", str(tmp_path / "o")), *words)


def test_missing_config_file(tmp_path):
    one_line_exit_2(ldbench("run", "--config", str(tmp_path / "nope.toml")), "nope.toml", "no such file")


def test_unknown_set_method_and_malformed_method_strings(tmp_path, plugin):
    out = ["--out", str(tmp_path / "o"), "--no-timing", "--executor", "serial"]
    one_line_exit_2(ldbench("run", "--sets", "planets", *out), "planets", "unknown")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "no-such-method", *out), "no-such-method", "unknown")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "pinv[c1=", *out), "pinv[c1=", "malformed")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "pinv[=3]", *out), "malformed")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "pinv[nonsense=3]", *out), "nonsense")
    one_line_exit_2(ldbench("run", "--sets", "beam[size=3]", *out), "size")
    one_line_exit_2(ldbench("run", "--quick", "--config", "default", *out), "--quick")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "cli-pinv", "--plugin", plugin, "--executor",
                            "serial", "--scheduler", "tcp://127.0.0.1:1", *out[:2]), "--scheduler")


def test_tiny_run_prints_the_summary(tmp_path, plugin):
    r = ldbench("run", "--sets", "beam", "random[size=12]", "--methods", "cli-pinv", "--plugin", plugin,
                "--out", str(tmp_path / "run"), "--executor", "serial", "--no-report", "--summary", "full")
    assert r.returncode == 0, r.stderr
    header = r.stdout.splitlines()[0].split()
    assert header[:4] == ["set", "method", "rows", "solved"]
    assert "in limits %" in r.stdout and "solve µs" in r.stdout
    rows = [line.split() for line in r.stdout.splitlines()[2:4]]
    assert rows[0][:4] == ["beam", "cli-pinv", "3", "100.0"]
    assert rows[1][:3] == ["random", "cli-pinv", "12"]
    assert f"results: {tmp_path / 'run'}" in r.stdout
    assert (tmp_path / "run" / "solutions.parquet").is_file() and not (tmp_path / "run" / "report.md").exists()
    again = ldbench("run", "--sets", "beam", "random[size=12]", "--methods", "cli-pinv", "--plugin", plugin,
                    "--out", str(tmp_path / "run"), "--executor", "serial", "--no-report")
    one_line_exit_2(again, "--resume")


def test_export_npz_round_trip(tmp_path):
    path = tmp_path / "beam.npz"
    assert cli.main(["export", "beam", "--out", str(path)]) == 0
    back = problems.ProblemSet.load(path)
    beam = problems.get_set("beam")
    np.testing.assert_array_equal(back.Y, beam.Y)
    assert list(back.names) == list(beam.names)


def test_export_qp_matrices(tmp_path):
    path = tmp_path / "random-qp.npz"
    assert cli.main(["export", "random[size=5]", "--format", "qp", "--out", str(path)]) == 0
    with np.load(path) as qp:
        assert str(qp["format"]) == export_cli.QP_FORMAT
        ps = problems.get_set("random", size=5)
        np.testing.assert_array_equal(qp["A"], ps.L)
        np.testing.assert_array_equal(qp["b"], ps.Y)
        np.testing.assert_array_equal(qp["lb"], ps.lower)
        np.testing.assert_array_equal(qp["ub"], ps.upper)
        assert qp["P"].shape == (5, 12, 12) and qp["G"].shape == (5, 0, 12) and qp["h"].shape == (5, 0)
        # Without active bounds, the QP optimum is the weighted minimum-norm solution: check its KKT system.
        P, A, b = qp["P"][0], qp["A"][0], qp["b"][0]
        kkt = np.block([[P, A.T], [A, np.zeros((6, 6))]])
        x = np.linalg.solve(kkt, np.concatenate([np.zeros(12), b]))[:12]
        np.testing.assert_allclose(x, np.linalg.pinv(A) @ b, atol=1e-9)


def test_export_bad_input(tmp_path):
    one_line_exit_2(ldbench("export", "planets"), "planets")
    one_line_exit_2(ldbench("export", "beam", "--out", str(tmp_path / "beam.txt")), ".npz")


# --- the rough edges of --out and --resume -----------------------------------------------------------

def test_out_naming_a_file_is_one_line_exit_2(tmp_path, plugin):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "cli-pinv", "--plugin", plugin, "--out",
                            str(target), "--executor", "serial"), str(target), "is a file")
    assert target.read_text() == "mine"


def test_out_into_a_folder_of_other_files_is_refused(tmp_path, plugin):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("x")
    one_line_exit_2(ldbench("run", "--sets", "beam", "--methods", "cli-pinv", "--plugin", plugin, "--out",
                            str(folder), "--executor", "serial"), "thesis.tex", "no run", "empty directory")
    assert sorted(p.name for p in folder.iterdir()) == ["thesis.tex"]
    empty = tmp_path / "empty"
    empty.mkdir()  # an empty folder is fine
    assert ldbench("run", "--sets", "beam", "--methods", "cli-pinv", "--plugin", plugin, "--out", str(empty),
                   "--executor", "serial", "--no-timing", "--no-report").returncode == 0


def test_resume_reads_the_configuration_from_run_json(tmp_path, plugin):
    out = str(tmp_path / "run")
    first = ("--sets", "beam", "random[size=6]", "--methods", "cli-pinv", "--plugin", plugin, "--no-timing",
             "--no-invariance")
    assert ldbench("run", *first, "--out", out, "--executor", "serial", "--no-report").returncode == 0
    r = ldbench("run", "--resume", "--out", out, "--executor", "serial", "--no-report")
    assert r.returncode == 0, r.stderr
    assert ldbench("run", "--resume", *first, "--out", out, "--executor", "serial", "--no-report").returncode == 0
    one_line_exit_2(ldbench("run", "--resume", "--out", out, "--sets", "beam"), "--sets: ['beam'] here",
                    "random[size=6]")
    one_line_exit_2(ldbench("run", "--resume", "--out", out, "--methods", "pinv"), "--methods: ['pinv'] here")
    one_line_exit_2(ldbench("run", "--resume", "--out", out, "--quick"), "--config")
    one_line_exit_2(ldbench("run", "--resume", "--out", str(tmp_path / "none")), "does not exist")


def test_the_run_ends_with_findings_and_both_report_paths(tmp_path, plugin):
    out = tmp_path / "run"
    r = ldbench("run", "--sets", "beam", "random[size=12]", "--methods", "cli-pinv", "s-inverse-qp", "qp-osqp",
                "--plugin", plugin, "--out", str(out), "--executor", "serial", "--no-invariance")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) <= 25, r.stdout
    assert "Findings:" in lines and lines[-2] == f"report: {out / 'report.md'}" and lines[-1].strip() == str(out / "report.html")
    assert "set " not in lines[0]  # no table without --summary full
    assert all(len(line) <= 100 for line in lines[lines.index("Findings:"):-2])
    full = ldbench("run", "--sets", "beam", "--methods", "cli-pinv", "--plugin", plugin, "--out", str(tmp_path / "b"),
                   "--executor", "serial", "--no-report", "--summary", "full")
    assert full.stdout.splitlines()[0].split()[:2] == ["set", "method"]
