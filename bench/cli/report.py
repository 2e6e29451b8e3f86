"""``ldbench report``: write the comparison report of a run."""

from __future__ import annotations

import sys


def cmd_report(args) -> int:
    from ldbench.bench.report import write_report  # the report's libraries load only for this command

    page = write_report(args.results, args.out, note=lambda line: print(f"ldbench: {line}", file=sys.stderr))
    print(f"report: {page.parent / 'report.md'} and {page}")
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("report", help="write the comparison report (Markdown + HTML with figures) of a run")
    p.add_argument("results", metavar="RESULTS", help="a results directory written by `ldbench run`")
    p.add_argument("--out", metavar="DIR", default=None, help="where to write the report (default: RESULTS)")
    p.set_defaults(handler=cmd_report)
