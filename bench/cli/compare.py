"""``ldbench compare``: two runs side by side (time ratios with their noise, accuracy changes)."""

from __future__ import annotations


def cmd_compare(args) -> int:
    import sys

    from ldbench.bench.report import load_run
    from ldbench.bench.report.data import COMPARE_COLUMNS
    from ldbench.bench.report.compare import compare, render, set_difference

    # only the columns the comparison reads: two runs of millions of rows each fit in memory
    run_a, run_b = load_run(args.run_a, COMPARE_COLUMNS), load_run(args.run_b, COMPARE_COLUMNS)
    warnings = {name: why for name in run_a.sets if name in run_b.sets
                for why in [set_difference(run_a, run_b, name)] if why}
    for name, why in warnings.items():
        print(f"ldbench compare: warning: set {name!r}: the runs' instances differ: {why}"
              + ("" if args.force else "; accuracy changes withheld (--force shows them)"), file=sys.stderr)
    text = render(compare(run_a, run_b, force=args.force), args.run_a, args.run_b, warnings, args.force)
    missing = sorted({(s, k) for s in run_a.sets for k in run_a.solutions.loc[run_a.solutions["set"] == s, "method_key"].unique()}
                     ^ {(s, k) for s in run_b.sets for k in run_b.solutions.loc[run_b.solutions["set"] == s, "method_key"].unique()})
    if missing:
        text += "\nIn one run only: " + ", ".join(f"{s} / `{k}`" for s, k in missing) + "\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    print(text, end="")
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("compare", help="compare two runs: time ratios (with noise) and accuracy changes per method")
    p.add_argument("run_a", metavar="RUN_A", help="the baseline results directory")
    p.add_argument("run_b", metavar="RUN_B", help="the results directory compared with it")
    p.add_argument("--out", metavar="FILE", default=None, help="also write the comparison (Markdown) to FILE")
    p.add_argument("--force", action="store_true",
                   help="show accuracy changes even on sets whose instances differ between the runs")
    p.set_defaults(handler=cmd_compare)
