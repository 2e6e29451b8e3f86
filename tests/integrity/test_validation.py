"""Bad instances and files are refused with one clear error; the report touches only its own files and
never copies raw HTML into report.md."""

import zipfile

import numpy as np
import pytest

from integrity_helpers import ldbench, run, tiny_config

from ldbench import problems
from ldbench.bench.report import render
from ldbench.problems import ProblemError

BASE = dict(mass=10.0, inertia=np.diag([0.1, 0.8, 0.9]), r1=[0.5, 0, 0], r2=[-0.5, 0, 0])


# --- LoadProblem ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("changes, words", [
    (dict(mass=True), ["mass", "True", "a real number (int or float, not bool or str)"]),
    (dict(mass="10"), ["mass", "'10'", "not bool or str"]),
    (dict(mass=np.array([10.0])), ["mass", "a real number"]),
    (dict(inertia=np.diag([0.1, 0.8, 0.9]) + 1e-3j), ["inertia", "is complex", "real numbers"]),
    (dict(r1=["0.5", "0", "0"]), ["r1", "is str", "real numbers"]),
    (dict(accel=[True, False, True]), ["accel", "is bool"]),
    (dict(sweep="0.5"), ["sweep", "a real number"]),
    (dict(extra={"M": "a matrix"}), ["extra['M']", "is str"]),
    (dict(extra={"M": [[1, 2], [3]]}), ["extra['M']", "not an array of numbers"]),
    (dict(extra={"M": [1, None]}), ["extra['M']", "real numbers"]),
    (dict(mass=1e300, accel=[1e300, 0, 0]), ["Y", "eq. 4", "finite"]),
    (dict(inertia=np.diag([1e300, 1e300, 1e300]), omega=[1e10, 1e10, 0], alpha=[1e10, 0, 0]), ["Y", "finite"]),
])
def test_bad_instances_are_refused_naming_the_field(changes, words):
    with pytest.raises(ProblemError) as info:
        problems.LoadProblem(**{**BASE, **changes})
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_good_numbers_in_any_numeric_type_are_accepted():
    p = problems.LoadProblem(**{**BASE, "mass": np.float32(10), "sweep": np.int64(3), "t": 1,
                                "r1": np.array([1, 0, 0], dtype=np.int32), "extra": {"c1": 0.5, "k": [1, 2]}})
    assert p.mass == 10.0 and p.sweep == 3.0 and p.r1.dtype == float and p.extra["k"].shape == (2,)
    np.testing.assert_allclose(p.Y, [0, 0, 98.1, 0, 0, 0], rtol=1e-15)


# --- ProblemSet.load --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    path = tmp_path_factory.mktemp("sets") / "random.npz"
    problems.get_set("random", size=5).save(path)
    return path


def written(path, data: bytes):
    path.write_bytes(data)
    return path


def rewrite(src, dst, drop=(), **replace):
    with np.load(src, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k not in drop}
    arrays.update(replace)
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)
    return dst


@pytest.mark.parametrize("make, words", [
    (lambda s, d: written(d, s.read_bytes()[:300]), ["cannot be read as .npz"]),
    (lambda s, d: written(d, b"PK\x03\x04" + b"\x00" * 100), ["cannot be read as .npz"]),
    (lambda s, d: written(d, b"hello"), ["cannot be read as .npz"]),
    (lambda s, d: rewrite(s, d, count=np.array(7)), ["entry 'mass' has 5 rows but count is 7"]),
    (lambda s, d: rewrite(s, d, count=np.array(3)), ["entry 'mass' has 5 rows but count is 3"]),
    (lambda s, d: rewrite(s, d, count=np.array(2.5)), ["count", "an integer >= 0"]),
    (lambda s, d: rewrite(s, d, drop=("r1",)), ["entry 'r1' is missing"]),
    (lambda s, d: rewrite(s, d, options_json=np.array("{not json")), ["options_json", "not valid JSON"]),
    (lambda s, d: rewrite(s, d, meta_json=np.array("[1]")), ["meta_json", "a JSON object"]),
    (lambda s, d: rewrite(s, d, format=np.array("something-else")), ["not an ldbench problem set"]),
    (lambda s, d: rewrite(s, d, mass=np.array([1.0, -1, 1, 1, 1])), ["instance 1", "mass"]),
])
def test_damaged_or_inconsistent_problem_files_are_one_problem_error(saved, tmp_path, make, words):
    path = make(saved, tmp_path / "bad.npz")
    with pytest.raises(ProblemError) as info:
        problems.ProblemSet.load(path)
    assert str(path) in str(info.value)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_a_damaged_member_of_a_problem_file_is_a_problem_error(saved, tmp_path):
    path = tmp_path / "bad.npz"
    with zipfile.ZipFile(saved) as src, zipfile.ZipFile(path, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, data[:len(data) // 2] if item.filename == "r1.npy" else data)
    with pytest.raises(ProblemError, match="r1|damaged|cannot"):
        problems.ProblemSet.load(path)


def test_a_good_problem_file_still_loads_bit_for_bit(saved):
    a, b = problems.get_set("random", size=5), problems.ProblemSet.load(saved)
    for p, q in zip(a, b):
        assert p.Y.tobytes() == q.Y.tobytes() and p.lower.tobytes() == q.lower.tobytes()


# --- the report ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_run(adversaries, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    cfg = tiny_config(["a-honest", "pinv"], sets=("beam", "lift"),
                      description='<img src=x onerror="alert(1)"> <script>alert(2)</script> &amp; `<kept>`')
    run(cfg, out, adversaries)
    return out


def test_report_out_removes_only_the_figures_it_wrote(small_run, tmp_path):
    out = tmp_path / "report"
    (out / "figures").mkdir(parents=True)
    mine = [out / "figures" / "my-plot.svg", out / "figures" / "photo.png"]
    for path in mine:
        path.write_text("the user's own file")
    assert ldbench("report", str(small_run), "--out", str(out)).returncode == 0
    written = set((out / "figures" / ".ldbench-figures").read_text().split())
    assert written and all((out / "figures" / name).is_file() for name in written)
    stale = out / "figures" / sorted(written)[0]
    assert ldbench("report", str(small_run), "--out", str(out)).returncode == 0
    assert all(path.read_text() == "the user's own file" for path in mine)
    assert stale.is_file()  # written again by the second report
    listed = set((out / "figures" / ".ldbench-figures").read_text().split())
    assert listed == written


def test_the_markdown_report_escapes_raw_html_of_the_description(small_run, tmp_path):
    assert ldbench("report", str(small_run), "--out", str(tmp_path)).returncode == 0
    md = (tmp_path / "report.md").read_text()
    assert "<img" not in md and "<script" not in md
    assert "&lt;img src=x onerror=" in md and "&lt;script>alert(2)&lt;/script>" in md
    assert "&amp;amp;" in md and "`<kept>`" in md  # shown as typed; code spans are literal already
    html = (tmp_path / "report.html").read_text()
    assert html.count("<script") == 1 and "&lt;script&gt;" in html  # the page's own sorting script alone


def test_markdown_escaping_leaves_ordinary_text_alone():
    text = "residual <= 1e-6, 0.01 m -> 100 m, Dolan & Moré, `a < b`"
    assert render._md_text(text) == text
