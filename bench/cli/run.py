"""``ldbench run``: a configuration run into a results directory, then its report (DESIGN section 9)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

import numpy as np

from ldbench.bench import ConfigError
from ldbench.bench.run.config import EXECUTORS, load_config

from .table import table as _table

if TYPE_CHECKING:
    from ldbench.bench.run import results


# --- run ---------------------------------------------------------------------------------------------------

def _resume_config(args: argparse.Namespace):
    """The configuration and plugins of the run ``--resume`` finishes, from its run.json; options given again
    must agree with it (a disagreement names the option)."""
    from pathlib import Path

    from ldbench.bench.run import config as run_config
    from ldbench.bench.run import loop as runner, results
    from ldbench.bench.run.lock import RunLock

    path = runner.resume_directory(args.out)
    with RunLock(path):  # a run that is in use is refused as such, before its options are compared
        pass
    identity = results.RunDirectory(path).read_run().get("identity") or {}
    if "config" not in identity:
        raise ConfigError(f"--resume {str(path)!r}: run.json records no configuration; start a new run")
    recorded = run_config.from_record(identity["config"])
    given = args.config or ("quick" if args.quick else None)
    base = load_config(given) if given else recorded
    config = base.with_overrides(sets=args.sets, methods=args.methods, no_timing=args.no_timing,
                                 no_invariance=args.no_invariance)
    why = run_config.first_difference(config, recorded)
    if why is not None:
        raise ConfigError(f"--resume {str(path)!r}: the options differ from the run being resumed ({why}); give "
                          f"only --resume --out {path}, or start a new run")
    plugins = list(identity.get("plugins", []))
    if args.plugin:
        mine = [str(Path(p).expanduser().resolve()) for p in args.plugin]
        if mine != plugins:
            raise ConfigError(f"--resume {str(path)!r}: the options differ from the run being resumed (--plugin: "
                              f"{mine!r} here, {plugins!r} in the run)")
    return config, plugins, path


def resume_command(run_dir) -> str:
    import shlex

    return f"ldbench run --resume --out {shlex.quote(str(run_dir))}"


def cmd_run(args: argparse.Namespace) -> int:
    from ldbench.bench.run import loop as runner

    if args.quick and args.config:
        raise ConfigError("--quick and --config exclude each other (--quick is --config quick)")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs!r} breaks the rule jobs >= 1")
    if args.resume:
        config, plugins, out = _resume_config(args)
    else:
        config = load_config(args.config or ("quick" if args.quick else "default"))
        config = config.with_overrides(sets=args.sets, methods=args.methods, no_timing=args.no_timing,
                                       no_invariance=args.no_invariance)
        plugins, out = args.plugin or (), args.out
    try:
        outcome = runner.run(config, out, resume=args.resume, executor=args.executor, jobs=args.jobs,
                             scheduler=args.scheduler, plugins=plugins, progress=args.progress)
    except runner.RunInterrupted as stop:
        print(f"ldbench: interrupted; run.json says interrupted; finish the run with: {resume_command(stop.run_dir)}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.summary == "full":
        rows = summary_rows(outcome.results)
        if rows:
            print(_table(rows, SUMMARY_HEADER))
            print()
    d = outcome.durations
    parts = [f"{name[:-2]} {d[name]:.1f} s" for name in
             ("build_sets_s", "compile_s", "reference_s", "solve_s", "timing_s", "combine_s") if name in d]
    print(f"results: {outcome.run_dir}  ({len(outcome.results.solutions)} rows; " + ", ".join(parts)
          + f"; total {d['total_s']:.1f} s)")
    if not args.no_report:
        from ldbench.bench import report

        with _report_progress(args.progress) as progress:
            written = report.write(outcome.run_dir, progress=progress)
        if written.findings:
            print("\nFindings:")
            for f in written.findings:
                print(_wrap(f.text))
        print(f"\nreport: {written.markdown}\n        {written.html}")
    if not outcome.complete:
        rows = outcome.results.run.get("rows", {})
        why = (f"{len(outcome.failures)} pieces of work failed" if outcome.failures else
               f"{rows.get('solutions')} of {rows.get('expected')} rows")
        print(f"ldbench: the run is incomplete ({why}); finish it with {resume_command(outcome.run_dir)}",
              file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0


FINDINGS_WIDTH = 100


def _wrap(text: str) -> str:
    """A finding for the terminal: its inline code marks dropped, wrapped to ``FINDINGS_WIDTH`` columns."""
    import textwrap

    return textwrap.fill(text.replace("`", ""), FINDINGS_WIDTH, initial_indent="- ", subsequent_indent="  ")


class _report_progress:
    """A progress bar over the report's sections on stderr (shown as for the run: a terminal, or --progress)."""

    def __init__(self, enabled: bool | None) -> None:
        self.enabled = enabled

    def __enter__(self):
        from tqdm.auto import tqdm

        disable = {None: None, True: False, False: True}[self.enabled]
        self.bar = tqdm(total=1, unit="section", file=sys.stderr, disable=disable, desc="report", leave=False,
                        dynamic_ncols=True)

        def progress(done: int, total: int, name: str) -> None:
            self.bar.total = total
            self.bar.n = done
            self.bar.set_description_str(f"report: {name}", refresh=True)

        return progress

    def __exit__(self, *exc) -> None:
        self.bar.close()


EXIT_INTERRUPTED = 130  # Ctrl-C; run.json says interrupted and --resume finishes the run
EXIT_INCOMPLETE = 3  # the run ended without every row (pieces of work failed); --resume finishes it


# --- the terminal summary ------------------------------------------------------------------------------

def summary_rows(res: results.RunResults) -> list[list[str]]:
    """Per set and method configuration: rows, success %, within-limits %, honest %, median residual, median
    internal torque under the non-squeezing definition (``ns_torque``) and the virtual stick (``vs_torque``),
    solve_us (median)."""
    sol = res.solutions
    if not len(sol):
        return []
    out = []
    groups = sol.groupby(["set", "method_key"], sort=False)
    for (set_name, key), g in groups:
        out.append([
            set_name, key, str(len(g)),
            f"{100 * (g['status'] == 'solved').mean():.1f}",
            f"{100 * g['within_limits'].mean():.1f}",
            f"{100 * g['honest'].mean():.1f}",
            _num(g["residual"].median(), "e"),
            _num(g["ns_torque"].median(), "g"),
            _num(g["vs_torque"].median(), "g"),
            _num(g["solve_us"].iloc[0] if g["solve_us"].notna().any() else math.nan, "g"),
        ])
    return out


SUMMARY_HEADER = ["set", "method", "rows", "solved %", "in limits %", "honest %", "residual", "ns_torque N·m",
                  "vs_torque N·m", "solve µs"]


def _num(x: float, style: str) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.1e}" if style == "e" else f"{x:.3g}"


def add_cli(sub) -> None:
    p = sub.add_parser("run", help="run the benchmark and write a results directory",
                       description="Run sets x methods, write results/<run-id>/ (run.json, solutions.parquet, "
                                   "timings.parquet, invariance.parquet) and print a summary. One run at a time "
                                   "may write a directory (a second one fails at once, naming the first).",
                       epilog="Exit codes: 0 the run is complete; 2 bad input, or a results directory that is in "
                              "use, damaged or cannot be written (one line on stderr); 3 the run ended "
                              "incomplete (finish it with --resume); 130 interrupted (Ctrl-C; resumable).")
    p.add_argument("--config", metavar="F", help="a TOML configuration file, or a built-in name: default, quick")
    p.add_argument("--quick", action="store_true", help="the small built-in configuration (about a minute)")
    p.add_argument("--sets", nargs="+", metavar="SET", help="run these sets instead (name or name[k=v,...])")
    p.add_argument("--methods", nargs="+", metavar="METHOD",
                   help="run these method strings on every set instead of the configuration's matrix")
    p.add_argument("--plugin", nargs="+", metavar="FILE", help="load methods from these Python files")
    p.add_argument("--out", metavar="DIR", help="the run directory (default: results/<date>-<time>-<config>)")
    p.add_argument("--resume", action="store_true",
                   help="finish the run in --out (default: the newest under results/), skipping existing rows; "
                        "the configuration comes from its run.json (options given again must agree with it)")
    p.add_argument("--no-timing", action="store_true", help="skip the timing phase")
    p.add_argument("--no-invariance", action="store_true", help="skip the invariance checks")
    p.add_argument("--executor", choices=EXECUTORS,
                   help="how the accuracy part runs (default: process: a method that ends its worker process "
                        "costs only that instance's row). With serial everything runs in this process, so a "
                        "method that ends the process (os._exit, a crash) ends the run; --resume goes on past "
                        "it (the instance is run once more, then recorded as error)")
    p.add_argument("--jobs", type=int, metavar="N", help="workers (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="with --executor dask: the address of a running scheduler")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--summary", choices=("findings", "full"), default="findings",
                   help="what the run prints at its end: the report's findings and its paths (default), or also "
                        "the full table of every set and method configuration (full)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="show the progress bar (default: when stderr is a terminal)")
    p.set_defaults(handler=cmd_run)


