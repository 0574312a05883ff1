"""Command-line interface: parse, make one API call, print. ``calibra --help`` lists commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from calibra_engine import __version__
from calibra_engine.errors import CalibraError

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_CLAIMS_FAILED, EXIT_USER_ERROR = 0, 1, 2

# every module in this package that defines ``register(commands)`` is a sub-command;
# this tuple fixes the order in --help (modules not listed follow alphabetically)
_COMMAND_ORDER = (
    "audit",
    "prune",
    "inspect",
    "watch",
    "predict",
    "certify",
    "compare",
    "report",
    "profile",
    "claims",
    "outcomes",
    "calibrate",
)

DESCRIPTION = """\
calibra tells you what is wrong with a robot demonstration dataset before you train on it,
and which subset to keep.

examples:
  calibra audit assets/demo                     audit the embedded demo dataset
  calibra audit path/to/lerobot_dataset --json  full report as JSON on stdout
  calibra audit demo.hdf5 --markdown report.md  robomimic/robosuite HDF5, Markdown report
"""


class _Parser(argparse.ArgumentParser):
    """argparse that exits with code 2 and a one-line message on bad usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        sys.stderr.write(f"calibra: error: {message}\n")
        raise SystemExit(EXIT_USER_ERROR)


def _command_modules() -> list[str]:
    import pkgutil

    found = [m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]
    found = [m for m in found if m not in ("render", "__main__")]
    ordered = [m for m in _COMMAND_ORDER if m in found]
    return ordered + sorted(m for m in found if m not in ordered)


def build_parser() -> argparse.ArgumentParser:
    """The ``calibra`` argument parser with every sub-command registered."""
    import importlib

    parser = _Parser(
        prog="calibra",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"calibra {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show full tracebacks for errors (for bug reports)"
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _command_modules():
        module = importlib.import_module(f"calibra_engine.cli.{name}")
        if hasattr(module, "register"):
            module.register(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``calibra``; returns the exit code (0 ok, 1 claims failed, 2 user error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        return int(args.handler(args) or EXIT_OK)
    except CalibraError as err:
        if args.debug:
            raise
        sys.stderr.write(f"calibra: error: {err}\n")
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        sys.stderr.write("calibra: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
