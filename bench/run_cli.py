"""``ldbench run`` and ``ldbench export`` (DESIGN section 9)."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np

import problems

from . import ConfigError
from .config import EXECUTORS, load_config


def _table(rows: list[list[str]], header: list[str]) -> str:
    from .cli import _table as table

    return table(rows, header)


# --- run ---------------------------------------------------------------------------------------------------

def cmd_run(args: argparse.Namespace) -> int:
    from . import runner

    if args.quick and args.config:
        raise ConfigError("--quick and --config exclude each other (--quick is --config quick)")
    config = load_config(args.config or ("quick" if args.quick else "default"))
    config = config.with_overrides(sets=args.sets, methods=args.methods, no_timing=args.no_timing,
                                   no_invariance=args.no_invariance)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs!r} breaks the rule jobs >= 1")
    outcome = runner.run(config, args.out, resume=args.resume, executor=args.executor, jobs=args.jobs,
                         scheduler=args.scheduler, plugins=args.plugin or (), progress=args.progress)
    rows = runner.summary_rows(outcome.results)
    if rows:
        print(_table(rows, runner.SUMMARY_HEADER))
    d = outcome.durations
    parts = [f"{name[:-2]} {d[name]:.1f} s" for name in
             ("build_sets_s", "reference_s", "solve_s", "timing_s", "combine_s") if name in d]
    print(f"\nresults: {outcome.run_dir}  ({len(outcome.results.solutions)} rows; " + ", ".join(parts)
          + f"; total {d['total_s']:.1f} s)")
    # Report hook: once bench.report provides write_report, every run writes its report here.
    if not args.no_report and importlib.util.find_spec("bench.report") is not None:
        from . import report

        if hasattr(report, "write_report"):
            written = report.write_report(outcome.run_dir)
            if written:
                print(f"report: {written}")
    if outcome.failures:
        print(f"ldbench: {len(outcome.failures)} pieces of work failed; finish them with "
              f"ldbench run --resume --out {outcome.run_dir}", file=sys.stderr)
        return 1
    return 0


def add_run(sub) -> None:
    p = sub.add_parser("run", help="run the benchmark and write a results directory",
                       description="Run sets x methods, write results/<run-id>/ (run.json, solutions.parquet, "
                                   "timings.parquet, invariance.parquet) and print a summary.")
    p.add_argument("--config", metavar="F", help="a TOML configuration file, or a built-in name: default, quick")
    p.add_argument("--quick", action="store_true", help="the small built-in configuration (about a minute)")
    p.add_argument("--sets", nargs="+", metavar="SET", help="run these sets instead (name or name[k=v,...])")
    p.add_argument("--methods", nargs="+", metavar="METHOD",
                   help="run these method strings on every set instead of the configuration's matrix")
    p.add_argument("--plugin", nargs="+", metavar="FILE", help="load methods from these Python files")
    p.add_argument("--out", metavar="DIR", help="the run directory (default: results/<date>-<time>-<config>)")
    p.add_argument("--resume", action="store_true",
                   help="finish the run in --out (default: the newest under results/), skipping existing rows")
    p.add_argument("--no-timing", action="store_true", help="skip the timing phase")
    p.add_argument("--no-invariance", action="store_true", help="skip the invariance checks")
    p.add_argument("--executor", choices=EXECUTORS, help="how the accuracy part runs (default: process)")
    p.add_argument("--jobs", type=int, metavar="N", help="workers (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="with --executor dask: the address of a running scheduler")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="show the progress bar (default: when stderr is a terminal)")
    p.set_defaults(handler=cmd_run)


# --- export -----------------------------------------------------------------------------------------------------

QP_FORMAT = "ldbench-qp-1"
QP_DOC = ("minimise 1/2 x^T P x + q^T x  s.t.  A x = b,  lb <= x <= ub,  G x <= h; per instance k: P[k] (12,12), "
          "q[k] (12,), A[k] (6,12), b[k] (6,), lb[k], ub[k] (12,) (+-inf: no bound), G[k] (m,12), h[k] (m,) "
          "(the joint-torque rows -tau_max <= bias + J^T f <= tau_max as [C; -C] x <= [tau_max - bias; "
          "tau_max + bias], m = 0 without arms; inf: no limit); x = f = [F1; n1; F2; n2] in SI units")


def qp_arrays(pset: problems.ProblemSet) -> dict[str, np.ndarray]:
    """The QP of every instance (``QP_DOC``), with the instance's own weights."""
    from methods import qp_common

    forms = [qp_common.formulate(p) for p in pset]
    shapes = {f.n_joint for f in forms}
    if len(shapes) > 1:
        raise ConfigError(f"export {pset.name!r}: instances have different numbers of joints ({sorted(shapes)}); "
                          f"the qp format needs one shape per set")
    G = np.stack([np.vstack([f.C, -f.C]) for f in forms])
    h = np.stack([np.concatenate([f.c_upper, -f.c_lower]) for f in forms])
    return {
        "format": np.array(QP_FORMAT), "doc": np.array(QP_DOC), "set_name": np.array(pset.name),
        "names": pset.names, "P": np.stack([np.diag(f.w) for f in forms]), "q": np.zeros((len(pset), 12)),
        "A": np.stack([f.L for f in forms]), "b": np.stack([f.Y for f in forms]),
        "lb": np.stack([f.lower for f in forms]), "ub": np.stack([f.upper for f in forms]), "G": G, "h": h,
    }


def cmd_export(args: argparse.Namespace) -> int:
    from .config import parse_set_spec

    spec = parse_set_spec(args.set, "export")
    pset = problems.get_set(spec.name, **spec.options)
    out = Path(args.out or f"{spec.name}{'' if args.format == 'npz' else '-qp'}.npz")
    if out.suffix != ".npz":
        raise ConfigError(f"--out {str(out)!r}: the rule is a file name ending in .npz")
    if args.format == "npz":
        pset.save(out)
    else:
        with open(out, "wb") as fh:
            np.savez(fh, **qp_arrays(pset))
    print(f"{out}: {len(pset)} instances of {pset.name!r} ({args.format})")
    return 0


def add_export(sub) -> None:
    p = sub.add_parser("export", help="write a problem set as .npz (instances) or as QP matrices",
                       description="npz: ProblemSet.save (bit-identical on load). qp: " + QP_DOC)
    p.add_argument("set", metavar="SET", help="set name, or name[k=v,...] with build options")
    p.add_argument("--format", choices=["npz", "qp"], default="npz", help="what to write (default: npz)")
    p.add_argument("--out", metavar="F", help="output file (.npz; default: SET.npz or SET-qp.npz)")
    p.set_defaults(handler=cmd_export)


def add_cli(sub) -> None:
    add_run(sub)
    add_export(sub)
