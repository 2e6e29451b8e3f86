"""``ldbench scale``: how the cost of a run grows with the set, per phase, in time and in memory.

Each size runs ``ldbench run`` end to end (accuracy only: no timing, no invariance) on
``random[size=N]`` in a fresh process, with an empty reference cache, so that no size profits from
another. While it runs, a thread samples the resident memory of that process and of its worker processes
(the sum, every ``SAMPLE_S`` seconds) and keeps the peak of each phase. The batch methods run on the whole
set; the per-call QP method runs on ``random[size=min(N, --cap)]`` in its own run, and the table says so
where the sample is capped.

Times per instance are the phase's wall time over the set's size (the accuracy phase also per row: one
row per instance and method). Where the workers build the pieces (``process``, ``dask``), the accuracy
phase includes building the instances and their reference; ``build in workers`` and ``reference in
workers`` give the worker-seconds of those parts, summed over the workers; ``grading copy in workers`` the
worker-seconds of each piece's grading copy, of what grading needs of its instances alone and of the batch
path's checks of the piece (its runs, its fingerprint as a set), once per piece, shared by every method graded
on it; and ``methods' calls`` and ``harness`` split the rest of the workers'
seconds per row: inside the methods' own calls, and around them. The machine and its load decide the times:
compare sizes within one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ldbench.bench import ConfigError

from .table import table as _table

SIZES = (10_000, 100_000, 1_000_000)
BIG = 10_000_000
BATCH_METHODS = ("s-inverse", "pinv", "s-inverse-qp")
PER_CALL_METHOD = "qp-qpsolvers"
CAP = 10_000
SAMPLE_S = 0.05
PHASES = ("build", "reference", "compile", "workers", "accuracy", "combine")
# Where the workers build the pieces (the process and dask executors), the accuracy phase includes the
# building of the instances and of their reference: their worker-seconds, summed over the workers.
WORKER_PARTS = ("build in workers", "reference in workers", "grading copy in workers")
# The accuracy phase's worker-seconds split: inside the methods' own calls (prepare, solve_batch, and the
# per-call solves of what a batch left unsolved), and the harness around them (copies, fingerprints,
# grading, the rows' table), per row.
ROW_PARTS = ("methods' calls", "harness")
PIECE = 10_000  # the largest piece of work (instances); smaller sets are cut into 4 pieces per worker


# --- resident memory of a process tree (Linux /proc) ----------------------------------------------------------

def _children(pid: int) -> list[int]:
    out = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out.extend(int(c) for c in fh.read().split())
    except (OSError, ValueError):
        pass
    return out


def _rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def tree_rss_bytes(pid: int | None = None) -> int:
    """Resident memory of process ``pid`` (default: this one) and all its descendants, in bytes."""
    todo, total, seen = [pid or os.getpid()], 0, set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        total += _rss_bytes(p)
        todo.extend(_children(p))
    return total


class PeakMemory:
    """A thread that samples ``tree_rss_bytes`` and keeps the peak per phase (``mark(name)`` starts one)."""

    def __init__(self, interval: float = SAMPLE_S) -> None:
        self.interval = interval
        self.current = "start"
        self.peaks: dict[str, int] = {}
        self.starts: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="ldbench-scale-memory", daemon=True)

    def _sample(self) -> None:
        rss = tree_rss_bytes()
        self.peaks[self.current] = max(self.peaks.get(self.current, 0), rss)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            self._sample()

    def mark(self, name: str) -> None:
        self._sample()  # the end of the phase before
        self.current = name
        self.starts[name] = time.perf_counter()
        self._sample()

    def __enter__(self) -> "PeakMemory":
        self.mark("start")
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


# --- one measured run (in a fresh process) ---------------------------------------------------------------------

def measure(size: int, methods: list[str], executor: str, jobs: int | None, out: str, chunk_size: int) -> dict:
    """Run ``random[size=size]`` with ``methods`` (accuracy only) into ``out``; phase seconds and peaks."""
    from dataclasses import replace

    from ldbench.bench.run import loop
    from ldbench.bench.run.config import load_config

    config = load_config("default")
    config = replace(config, chunk_size=chunk_size,
                     limits=replace(config.limits, instances=max(size, config.limits.instances)))
    config = config.with_overrides(sets=[f"random[size={size}]"], methods=methods, no_timing=True,
                                   no_invariance=True)
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        outcome = loop.run(config, out, executor=executor, jobs=jobs, progress=False, note=lambda text: None,
                           phase=mem.mark)
        total = time.perf_counter() - t0
    d = outcome.durations
    seconds = {"build": d.get("build_sets_s"), "reference": d.get("reference_s"), "compile": d.get("compile_s"),
               "workers": d.get("workers_s"), "accuracy": d.get("solve_s"),
               "build in workers": d.get("worker_build_s"), "reference in workers": d.get("worker_reference_s"),
               "grading copy in workers": d.get("worker_grading_copy_s"),
               "methods' calls": d.get("worker_method_s"),
               "harness": None if d.get("worker_task_s") is None else
               d["worker_task_s"] - d.get("worker_method_s", 0.0) - d.get("worker_build_s", 0.0)
               - d.get("worker_reference_s", 0.0) - d.get("worker_grading_copy_s", 0.0),
               "combine": d.get("combine_s")}
    per_method = {}
    for parts_of in outcome.results.run.get("work_parts", {}).values():
        for key, parts in parts_of.items():
            inside = parts.get("method", 0.0)
            around = (parts.get("task", 0.0) - inside - parts.get("build", 0.0) - parts.get("reference", 0.0)
                      - parts.get("grading_copy", 0.0))
            per_method[key] = {"method_us_per_row": 1e6 * inside / size, "harness_us_per_row": 1e6 * around / size}
    return {"size": size, "methods": methods, "rows": outcome.results.rows, "per_method": per_method,
            "complete": outcome.complete, "seconds": seconds, "total_s": total,
            "peak_mb": {k: v / 2**20 for k, v in mem.peaks.items()},
            "peak_total_mb": max(mem.peaks.values()) / 2**20}


def _child(argv: list[str]) -> int:
    spec = json.loads(argv[0])
    result = measure(spec["size"], spec["methods"], spec["executor"], spec["jobs"], spec["out"], spec["chunk_size"])
    Path(spec["result"]).write_text(json.dumps(result))
    return 0


def piece_size(size: int, jobs: int | None) -> int:
    """Instances per piece of work: ``PIECE``, or fewer, so that every worker gets about four pieces."""
    workers = jobs or os.cpu_count() or 1
    return max(1, min(PIECE, -(-size // (4 * workers))))


def _run_fresh(size: int, methods: list[str], args, work: Path) -> dict:
    """``measure`` in a new Python process with a reference cache of its own (so nothing is cached)."""
    tag = f"{size}-{len(list(work.iterdir()))}"
    spec = {"size": size, "methods": methods, "executor": args.executor, "jobs": args.jobs,
            "out": str(work / f"run-{tag}"), "chunk_size": args.chunk_size or piece_size(size, args.jobs),
            "result": str(work / f"result-{tag}.json")}
    env = dict(os.environ, LDBENCH_CACHE=str(work / f"cache-{tag}"))
    code = ("import sys; from ldbench.bench.cli.scale import _child; sys.exit(_child(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, json.dumps(spec)], env=env)
    if proc.returncode != 0:
        raise ConfigError(f"ldbench scale: the run of random[size={size}] with {', '.join(methods)} ended with "
                          f"exit code {proc.returncode}")
    return json.loads(Path(spec["result"]).read_text())


def rows_of(result: dict, label: str, note: str = "") -> list[list[str]]:
    """Table rows of one measured run: one per phase, then the whole run."""
    n, methods = result["size"], len(result["methods"])
    out = []
    for name in (*PHASES, *WORKER_PARTS, *ROW_PARTS):
        s = result["seconds"].get(name)
        if s is None:
            continue
        per = 1e6 * s / n
        per_row = f"{1e6 * s / (n * methods):.3g}" if name in ("accuracy", *ROW_PARTS) else ""
        out.append([f"{n:.0e}".replace("e+0", "e"), label, name, f"{s:.2f}", f"{per:.3g}", per_row,
                    f"{result['peak_mb'][name]:.0f}" if name in result["peak_mb"] else "", note])
    out.append([f"{n:.0e}".replace("e+0", "e"), label, "total", f"{result['total_s']:.2f}",
                f"{1e6 * result['total_s'] / n:.3g}", "", f"{result['peak_total_mb']:.0f}", note])
    return out


HEADER = ["size", "methods", "phase", "seconds", "µs / instance", "µs / row", "peak RSS MB", "note"]


def cmd_scale(args: argparse.Namespace) -> int:
    sizes = list(args.sizes or SIZES) + ([BIG] if args.big else [])
    for n in sizes:
        if n < 1:
            raise ConfigError(f"--sizes {n!r} breaks the rule size >= 1")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ConfigError(f"--chunk-size {args.chunk_size!r} breaks the rule chunk size >= 1")
    if args.cap < 1:
        raise ConfigError(f"--cap {args.cap!r} breaks the rule cap >= 1")
    batch = list(args.methods or BATCH_METHODS)
    rows: list[list[str]] = []
    results: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="ldbench-scale-", dir=args.workdir) as tmp:
        work = Path(tmp)
        for n in sizes:
            print(f"random[size={n}]: {', '.join(batch)} ...", file=sys.stderr, flush=True)
            res = _run_fresh(n, batch, args, work)
            results.append(res)
            rows += rows_of(res, "+".join(batch))
            if args.per_call:
                m = min(n, args.cap)
                note = f"capped: random[size={m}] of {n}" if m < n else ""
                print(f"random[size={m}]: {args.per_call} ...", file=sys.stderr, flush=True)
                res = _run_fresh(m, [args.per_call], args, work)
                res["capped_from"] = n
                results.append(res)
                rows += rows_of(res, args.per_call, note)
    print(_table(rows, HEADER))
    per_method = [[f"{r['size']:.0e}".replace("e+0", "e"), key, f"{v['method_us_per_row']:.3g}",
                   f"{v['harness_us_per_row']:.3g}"] for r in results for key, v in r.get("per_method", {}).items()]
    if per_method:
        print("\nPer method, in the workers (building the pieces and their reference left out):")
        print(_table(per_method, ["size", "method", "µs / row in its calls", "µs / row harness"]))
    print(f"\n(ldbench scale --sizes {' '.join(str(n) for n in sizes)} --executor {args.executor}"
          + (f" --jobs {args.jobs}" if args.jobs else "")
          + (f" --chunk-size {args.chunk_size}" if args.chunk_size else "") + f"; {os.cpu_count()} CPUs; "
          "peak RSS = the run's process and its workers together)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


def _size(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (sizes such as 10000 or 1e6)") from None
    if value != int(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
    return int(value)


def add_cli(sub) -> None:
    p = sub.add_parser("scale", help="measure how a run's time and memory grow with the set (random[size=N])",
                       description="Run random[size=N] end to end for each size (accuracy only, each size in a "
                                   "fresh process with an empty reference cache) and print, per phase, the "
                                   "seconds, the time per instance and the peak resident memory.")
    p.add_argument("--sizes", nargs="+", type=_size, metavar="N", help="set sizes (default 1e4 1e5 1e6)")
    p.add_argument("--big", action="store_true", help="add 1e7")
    p.add_argument("--methods", nargs="+", metavar="METHOD",
                   help=f"the batch methods (default: {' '.join(BATCH_METHODS)})")
    p.add_argument("--per-call", default=PER_CALL_METHOD, metavar="METHOD",
                   help=f"a per-call method run in its own run on a capped sample (default {PER_CALL_METHOD}; "
                        "'' for none)")
    p.add_argument("--cap", type=_size, default=CAP, help=f"instances of the per-call method's sample (default {CAP})")
    p.add_argument("--executor", default="process", choices=("serial", "process", "dask"))
    p.add_argument("--jobs", type=int, metavar="N", help="workers (default: the machine's cores)")
    p.add_argument("--chunk-size", type=int, metavar="K",
                   help=f"instances per piece of work (default: {PIECE}, or fewer so that each worker gets four)")
    p.add_argument("--workdir", metavar="DIR", help="where the runs are written (default: a temporary directory)")
    p.add_argument("--json", metavar="FILE", help="also write the measurements as JSON")
    p.set_defaults(handler=cmd_scale)
