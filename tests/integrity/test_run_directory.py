"""One writer per run directory, and results that never vanish.

A second run into a directory in use fails at once, naming the first one's pid; chunk names never collide.
Damaged files (a chunk, a final parquet file, run.json, a reference-cache entry, ``chunks`` being a file)
give one line naming the file and what is wrong with it, and exit 2; ``--resume`` and ``report`` skip a
damaged chunk and say so, and the resume solves its rows again. A read-only directory and a full disk give
one line each, and nothing written before is lost."""

import json
import shlex
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from integrity_helpers import env, ldbench, ldbench_process, one_line

from ldbench import problems
from ldbench.bench.grade import reference
from ldbench.bench.run import results

TIMING = ["solve_us", "solve_us_p95", "prepare_us", "batch_ns"]
RUN_ARGS = ["--sets", "beam", "random[size=12]", "--methods", "a-honest", "pinv", "--no-timing", "--no-report"]


def rows(frame):
    return frame.drop(columns=TIMING).reset_index(drop=True)


# --- one writer ------------------------------------------------------------------------------------------

def test_a_second_run_into_a_directory_in_use_fails_at_once_naming_the_first(adversaries, tmp_path):
    out = tmp_path / "r"
    first = subprocess.Popen([sys.executable, "-m", "ldbench.bench.cli", "run", "--sets", "random[size=12]",
                              "--methods", "a-slow[seconds=0.3]", "--plugin", adversaries, "--executor", "serial",
                              "--no-timing", "--no-invariance", "--no-report", "--out", str(out)],
                             env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (out / "run.json").exists():
            time.sleep(0.05)
        for resume in ([], ["--resume"]):
            t0 = time.perf_counter()
            # a set that takes long to build: the refusal comes before it is built
            r = ldbench("run", "--sets", "random[size=90000]", "--methods", "a-slow[seconds=0.3]",
                        "--plugin", adversaries, "--no-timing", "--no-invariance", "--out", str(out), *resume)
            one_line(r, 2, "is in use by another ldbench run", f"pid {first.pid}")
            assert time.perf_counter() - t0 < 5
    finally:
        first.kill()
        first.wait()
    # the lock went with its holder, even killed: the interrupted run can be resumed
    from ldbench.bench.run import lock

    with lock.RunLock(out):
        pass


def test_chunk_names_never_collide(tmp_path):
    a, b = results.RunDirectory(tmp_path / "r"), results.RunDirectory(tmp_path / "r")
    a.create()
    frame = pd.DataFrame([{"set": "s", "method": "m", "method_key": "m", "method_hash": "h", "sample": 1,
                           "rounds": 1, "status": "ok", "message": ""}])
    paths = {a.write_chunk("timings", frame), b.write_chunk("timings", frame), a.write_chunk("timings", frame)}
    assert len(paths) == 3 and all(p.is_file() for p in paths)
    assert len(a.chunk_files("timings")) == 3


# --- damaged files ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def complete(adversaries, tmp_path_factory):
    """A complete run of ``RUN_ARGS`` (serial, no timing)."""
    out = tmp_path_factory.mktemp("complete") / "run"
    r = ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--executor", "serial", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out, results.load(out)


def interrupted_copy(complete, tmp_path):
    """The complete run as a run interrupted after writing its solutions in four chunks."""
    src, _ = complete
    out = tmp_path / "interrupted"
    shutil.copytree(src, out)
    rd = results.RunDirectory(out)
    rd.create()
    sol = pd.read_parquet(out / "solutions.parquet")
    for part in np.array_split(np.arange(len(sol)), 4):
        rd.write_chunk("solutions", sol.iloc[part])
    (out / "solutions.parquet").unlink()
    info = json.loads((out / "run.json").read_text())
    info["state"] = "running"
    (out / "run.json").write_text(json.dumps(info))
    return out


def damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncated" else b"\x00garbage\xff" * 50)


def test_report_and_resume_skip_a_damaged_chunk_and_resume_solves_its_rows_again(adversaries, complete, tmp_path):
    out = interrupted_copy(complete, tmp_path)
    chunks = sorted((out / "chunks").glob("solutions-*.arrow"))
    damage(chunks[1], "truncated")
    damage(chunks[2], "garbage")
    r = ldbench("report", str(out), "--out", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if "damaged" in line]
    assert len(lines) == 2 and chunks[1].name in lines[0] and chunks[2].name in lines[1]
    assert all("skipped" in line for line in lines)
    r = ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--executor", "serial", "--resume", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sum("is damaged" in line and "solved again" in line for line in r.stderr.splitlines()) == 2
    res = results.load(out)
    assert res.complete
    pd.testing.assert_frame_equal(rows(res.solutions), rows(complete[1].solutions))


@pytest.mark.parametrize("name, how", [("solutions.parquet", "truncated"), ("solutions.parquet", "garbage"),
                                       ("invariance.parquet", "garbage")])
def test_a_damaged_final_file_is_one_line_and_exit_2(adversaries, complete, tmp_path, name, how):
    out = tmp_path / "r"
    shutil.copytree(complete[0], out)
    damage(out / name, how)
    one_line(ldbench("report", str(out)), 2, name, "is damaged")
    one_line(ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--resume", "--out", str(out)), 2, name,
             "is damaged")


@pytest.mark.parametrize("content, words", [
    (b"{\"format\": \"ldbench-run-1\", \"sta", ["run.json", "not valid JSON"]),
    (b"\xff\xfe\x00garbage", ["run.json", "not valid JSON"]),
    (b"[1, 2, 3]", ["run.json", "a JSON list, not an object"]),
    (b'{"plan": [{"set": "beam"}]}', ["run.json", "plan entry 0"]),
])
def test_a_damaged_run_json_is_one_line_and_exit_2(adversaries, complete, tmp_path, content, words):
    out = tmp_path / "r"
    shutil.copytree(complete[0], out)
    (out / "run.json").write_bytes(content)
    one_line(ldbench("report", str(out)), 2, *words)
    if b"plan" not in content:
        one_line(ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--resume", "--out", str(out)), 2, *words)


def test_chunks_being_a_file_is_one_line_and_exit_2(adversaries, complete, tmp_path):
    out = interrupted_copy(complete, tmp_path)
    shutil.rmtree(out / "chunks")
    (out / "chunks").write_text("not a directory")
    one_line(ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--resume", "--out", str(out)), 2, "chunks",
             "is a file, not a directory")
    one_line(ldbench("report", str(out)), 2, "chunks", "is a file, not a directory")
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / "chunks").write_text("")
    one_line(ldbench("run", *RUN_ARGS, "--plugin", adversaries, "--out", str(fresh)), 2, "chunks")


@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_a_damaged_reference_cache_entry_is_computed_again(tmp_path, how):
    pset = problems.get_set("random", size=20)
    first = reference.get_reference(pset, tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    damage(entry, how)
    with pytest.warns(UserWarning, match="damaged"):
        again = reference.get_reference(pset, tmp_path)
    np.testing.assert_array_equal(again.f, first.f)
    assert list(again.verdict) == list(first.verdict)
    assert reference.Reference.load(entry).key == first.key  # replaced by a good file


# --- read-only directories and full disks ---------------------------------------------------------------

def _namespace() -> list[str] | None:
    """A command prefix that runs a shell in a private mount namespace (root, or an unprivileged user
    namespace), or None where neither works."""
    for prefix in (["unshare", "--mount"], ["unshare", "--user", "--map-root-user", "--mount"]):
        try:
            if subprocess.run([*prefix, "true"], capture_output=True, timeout=10).returncode == 0:
                return prefix
        except (OSError, subprocess.SubprocessError):
            continue
    return None


NAMESPACE = _namespace()
needs_mounts = pytest.mark.skipif(NAMESPACE is None, reason="cannot make a private mount namespace here "
                                                           "(unshare --mount needs root or user namespaces)")


def in_namespace(script: str, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([*NAMESPACE, "sh", "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          timeout=timeout, env=env())


LDBENCH = f"{sys.executable} -m ldbench.bench.cli"


@needs_mounts
def test_a_read_only_directory_is_one_line_and_nothing_is_lost(adversaries, complete, tmp_path):
    out = interrupted_copy(complete, tmp_path)
    before = sorted((p.name, p.read_bytes()) for p in (out / "chunks").iterdir())
    ro = tmp_path / "ro"
    ro.mkdir()
    r = in_namespace(f'''
        mount --bind {out} {out} && mount -o remount,bind,ro {out} {out} || exit 99
        mount --bind {ro} {ro} && mount -o remount,bind,ro {ro} {ro} || exit 99
        {LDBENCH} run {shlex.join(RUN_ARGS)} --plugin {adversaries} --resume --out {out} > /dev/null 2> {tmp_path}/resume.err
        echo "resume $?"
        {LDBENCH} run {shlex.join(RUN_ARGS)} --plugin {adversaries} --out {ro}/new > /dev/null 2> {tmp_path}/new.err
        echo "new $?"
        {LDBENCH} report {complete[0]} --out {ro}/report > /dev/null 2> {tmp_path}/report.err
        echo "report $?"
    ''')
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["resume", "2", "new", "2", "report", "2"], r.stdout
    for name in ("resume", "new", "report"):
        err = (tmp_path / f"{name}.err").read_text().strip().splitlines()
        assert len(err) == 1 and "Read-only file system" in err[0] and "Traceback" not in err[0], err
    assert sorted((p.name, p.read_bytes()) for p in (out / "chunks").iterdir()) == before


@needs_mounts
def test_a_full_disk_is_one_line_and_resume_after_freeing_space_is_exact(adversaries, tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    args = shlex.join(["--sets", "random[size=300]", "lift[rate=50.0]", "--methods", "pinv", "s-inverse[c1=0,1]",
                       "a-honest", "--plugin", adversaries, "--no-timing", "--no-report", "--no-invariance",
                       "--executor", "serial"])
    r = in_namespace(f'''
        mount -t tmpfs -o size=500k tmpfs {disk} || exit 99
        {LDBENCH} run {args} --out {disk}/run > /dev/null 2> {tmp_path}/full.err
        echo "full $?"
        ls {disk}/run/chunks | grep -c arrow
        mount -o remount,size=64m {disk}
        {LDBENCH} run {args} --resume --out {disk}/run > /dev/null 2> {tmp_path}/resume.err
        echo "resume $?"
        cp -r {disk}/run {tmp_path}/resumed
    ''')
    assert r.returncode == 0, r.stderr
    words = r.stdout.split()
    assert words[:2] == ["full", "2"] and int(words[2]) >= 2 and words[3:] == ["resume", "0"], (r.stdout, r.stderr)
    err = (tmp_path / "full.err").read_text().strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "everything written before is kept" in err[0]
    fresh = ldbench_process("run", *shlex.split(args), "--out", tmp_path / "fresh")
    assert fresh.returncode == 0, fresh.stderr
    resumed, reference_run = results.load(tmp_path / "resumed"), results.load(tmp_path / "fresh")
    assert resumed.complete
    pd.testing.assert_frame_equal(rows(resumed.solutions).drop(columns="method_hash"),
                                  rows(reference_run.solutions).drop(columns="method_hash"))


def test_a_write_that_fails_is_one_line_naming_the_file(tmp_path, monkeypatch):
    """The same path without mounts: any OSError of a write (here ENOSPC) becomes a ResultsError."""
    from ldbench.bench import ResultsError

    rd = results.RunDirectory(tmp_path / "r")
    rd.create()

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results.feather, "write_feather", full)
    frame = pd.DataFrame([{"set": "s", "method": "m", "method_key": "m", "method_hash": "h", "sample": 1,
                           "rounds": 1, "status": "ok", "message": ""}])
    with pytest.raises(ResultsError, match="No space left on device.*everything written before is kept"):
        rd.write_chunk("timings", frame)
    assert not list(rd.chunks.iterdir())  # no temporary file left behind
