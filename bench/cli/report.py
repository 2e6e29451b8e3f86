"""``ldbench report``: write the comparison report of a run."""

from __future__ import annotations

import argparse
import sys


def cmd_report(args) -> int:
    from ldbench.bench.report import write  # the report's libraries load only for this command

    from .run import _report_progress

    with _report_progress(args.progress) as progress:
        written = write(args.results, args.out, note=lambda line: print(f"ldbench: {line}", file=sys.stderr),
                        progress=progress)
    print(f"report: {written.markdown}\n        {written.html}")
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("report", help="write the comparison report (Markdown + HTML with figures) of a run")
    p.add_argument("results", metavar="RESULTS", help="a results directory written by `ldbench run`")
    p.add_argument("--out", metavar="DIR", default=None, help="where to write the report (default: RESULTS)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="show a progress bar over the sections (default: when stderr is a terminal)")
    p.set_defaults(handler=cmd_report)
