"""``ldbench check-method``: the method contract suite (``ldbench.methods.contract``) against a method
string or a plugin file, pass/fail per check."""

from __future__ import annotations

import argparse
import itertools
import warnings
from pathlib import Path
from typing import Any

from ldbench.methods import Method, MethodError, registry
from ldbench.methods.contract import entry_class, format_results, run_contract


def _targets(target: str) -> list[tuple[str, type[Method], dict[str, Any]]]:
    path = Path(target)
    if target.endswith(".py") or path.is_file():
        out = []
        for name in registry.load_plugin(path):
            entry = registry.entry(name)
            if entry.cls is None:
                raise MethodError(f"plugin {target!r}: {entry.reason}")
            out.append((f"{name} ({entry.source})", entry.cls, {}))
        return out
    name, grid = registry.parse(target)
    cls = entry_class(name)
    keys = list(grid)
    out = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        params = dict(zip(keys, combo))
        label = name if not params else f"{name}[{','.join(f'{k}={v}' for k, v in params.items())}]"
        out.append((label, cls, params))
    return out


def cmd_check_method(args: argparse.Namespace) -> int:
    for path in args.plugin or ():
        registry.load_plugin(path)
    failed = False
    blocks = []
    for label, cls, params in _targets(args.method):
        with warnings.catch_warnings(record=True) as caught:  # the method's warnings: counted, not interleaved
            warnings.simplefilter("always")
            results = run_contract(cls, params)
        failed |= any(r.outcome == "fail" for r in results)
        block = format_results(f"check-method {label}", results)
        if caught:
            texts = [f"{w.category.__name__}: {w.message}" for w in caught]
            top = max(set(texts), key=texts.count)
            block += f"\nwarnings raised by its calls: {len(texts)} (most often {texts.count(top)} x \"{top}\")"
        blocks.append(block)
    print("\n\n".join(blocks))
    return 1 if failed else 0


def add_cli(sub) -> None:
    p = sub.add_parser("check-method", help="run the method contract suite against a method or a plugin file",
                       description="Run the method contract suite and print pass/fail per check. "
                                   "Exit code 0 if every check passes, 1 if one fails.")
    p.add_argument("method", metavar="NAME|FILE", help='a method string ("s-inverse[c1=0.7]"; a grid checks '
                                                       'each configuration) or a plugin file my_method.py')
    p.add_argument("--plugin", action="append", metavar="PATH", help="load this plugin file first (repeatable)")
    p.set_defaults(handler=cmd_check_method)
