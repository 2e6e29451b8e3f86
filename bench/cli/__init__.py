"""The ``ldbench`` command (DESIGN section 9).

Bad input ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ldbench.bench import ConfigError, __version__
from ldbench.problems import ProblemError


def _user_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [ProblemError, ConfigError]
    try:
        from ldbench.methods import MethodError
        errors.append(MethodError)
    except ImportError:  # pragma: no cover - methods is part of the distribution
        pass
    return tuple(errors)


# Each entry is "module:function"; the function adds one subcommand to the subparsers and sets its
# ``handler`` (which returns the exit code). Modules are imported when the parser is built.
COMMANDS: list[str] = [
    "ldbench.bench.cli.listing:add_cli",
    "ldbench.bench.cli.check_method:add_cli",
    "ldbench.bench.cli.scaffold:add_cli",
    "ldbench.bench.cli.run:add_cli",
    "ldbench.bench.cli.export:add_cli",
    "ldbench.bench.cli.report:add_cli",
    "ldbench.bench.cli.compare:add_cli",
    "ldbench.bench.cli.speed:add_cli",
    "ldbench.bench.cli.simulate:add_cli",
    "ldbench.bench.cli.scale:add_cli",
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
