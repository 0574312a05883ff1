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
and which subset to keep. DATASET is a directory, a file, or a Hugging Face Hub id (user/name).

examples (one per command; calibra COMMAND --help shows more):
  calibra audit assets/demo                             audit the embedded demo dataset
  calibra prune assets/demo --keep 0.3 --out keep.json  choose the 30% worth training on
  calibra inspect assets/demo                           open the visual inspector
  calibra watch recordings/ --once                      score each recorded episode, with advice
  calibra predict assets/demo --policy act              predicted training success, every deduction
  calibra certify mydata --policy act --min-score 70    exit 0 pass / 1 fail (for CI)
  calibra compare old_dataset new_dataset               per-metric differences with 95% CIs
  calibra report assets/demo --html demo.html           one self-contained HTML report
  calibra profile mydata --name mydata                  measure a reference dataset for the claims
  calibra claims                                        every claim with its evidence and confidence
  calibra outcomes list                                 recorded predictions and observed outcomes
  calibra calibrate --policy act                        refit the predictor from recorded outcomes
"""

# a closed stdout (``calibra outcomes list | head``) ends the command quietly, as in
# other Unix tools; 128 + SIGPIPE is what a shell reports for a process killed by it
EXIT_BROKEN_PIPE = 141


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
    """Run ``calibra``; returns the exit code (0 ok, 1 claims failed, 2 user error).

    A reader closing stdout early (``| head``) ends the command with exit code 141 and no
    traceback, whichever command was writing.
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except SystemExit as stop:  # rich's Console.on_broken_pipe: SystemExit(1), stdout -> null
        if stop.code == 1 and _stdout_is_devnull():
            return EXIT_BROKEN_PIPE
        raise


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot raise again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (tests capture it)
        pass


def _stdout_is_devnull() -> bool:
    import os

    try:
        here, null = os.fstat(sys.stdout.fileno()), os.stat(os.devnull)
    except (OSError, ValueError):
        return False
    return (here.st_dev, here.st_ino) == (null.st_dev, null.st_ino)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        code = int(args.handler(args) or EXIT_OK)
        sys.stdout.flush()  # a closed pipe shows here, inside main, not at interpreter exit
        return code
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
