"""The ``ldbench`` command (DESIGN section 9).

Bad input ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

import numpy as np

import problems
from problems import ProblemError

from . import ConfigError, __version__


def _user_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [ProblemError, ConfigError]
    try:
        from methods import MethodError
        errors.append(MethodError)
    except ImportError:  # pragma: no cover - methods is part of the distribution
        pass
    return tuple(errors)


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


# --- list ---------------------------------------------------------------------------------------------

def _list_sets() -> str:
    rows = []
    for name in problems.available_sets():
        info = problems.set_info(name)
        size = len(problems.get_set(name))
        options = ", ".join(f"{k}={v!r}" for k, v in info.options.items()) or "-"
        rows.append([name, str(size), "yes" if info.default else "no", options, info.description])
    return _table(rows, ["set", "size", "default", "options", "description"])


def _show_default(value) -> str:
    if isinstance(value, np.ndarray):
        return f"zeros{value.shape}" if not value.any() else f"array{value.shape}".replace(" ", "")
    return repr(value)


def _list_methods() -> str:
    import methods

    rows = []
    for name, entry in methods.registry.discover().items():
        params = ", ".join(f"{k}={_show_default(v)}" for k, v in entry.parameters.items()) or "-"
        caps = ", ".join(sorted(entry.capabilities)) or "-"
        state = "available" if entry.available else f"unavailable: {entry.reason}"
        rows.append([name, params, caps, state, entry.summary])
    return _table(rows, ["method", "parameters (defaults)", "capabilities", "status", "summary"])


def cmd_list(args: argparse.Namespace) -> int:
    what = args.what or "all"
    parts = []
    if what in ("sets", "all"):
        parts.append(_list_sets())
    if what in ("methods", "all"):
        try:
            parts.append(_list_methods())
        except ModuleNotFoundError as exc:  # methods not importable in a broken install
            raise ConfigError(f"methods: cannot be listed ({exc})") from None
    print("\n\n".join(parts))
    return 0


def add_list(sub) -> None:
    p = sub.add_parser("list", help="list the problem sets or the methods")
    p.add_argument("what", nargs="?", choices=["sets", "methods"], help="what to list (default: both)")
    p.set_defaults(handler=cmd_list)


# Each entry is "module:function"; the function adds one subcommand to the subparsers and sets its
# ``handler`` (which returns the exit code). Modules are imported when the parser is built.
COMMANDS: list[str] = [
    "bench.cli:add_list",
    "bench.contract:add_cli",
    "bench.scaffold:add_cli",
    "bench.run_cli:add_cli",
    "bench.report:add_cli",
    "bench.compare:add_cli",
    "bench.speed:add_cli",
]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage too by default)
        self.exit(2, f"ldbench: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="ldbench",
        description="Benchmark suite for dynamic load distribution when two manipulators hold one rigid object.",
    )
    parser.add_argument("--version", action="version", version=f"ldbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for spec in COMMANDS:
        module, _, func = spec.partition(":")
        getattr(importlib.import_module(module), func)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 0
    try:
        return int(args.handler(args) or 0)
    except _user_errors() as exc:
        print(f"ldbench: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ldbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
