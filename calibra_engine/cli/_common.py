"""Options and helpers shared by several sub-commands (dataset loading, output writing)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from calibra_engine.atomic import write_text_atomic
from calibra_engine.formats.detect import CONTROLS
from calibra_engine.formats.detect import FORMATS as ADAPTER_FORMATS

if TYPE_CHECKING:  # numpy stays unimported until a command loads data
    from calibra_engine.batch import EpisodeBatch

__all__ = [
    "add_command",
    "add_control_argument",
    "add_dataset_arguments",
    "load_with_progress",
    "resolve_dataset_argument",
    "write_text_atomic",
]

#: ``--format`` choices: the adapter registry's names (formats/detect.py imports no numpy)
FORMATS = ("auto", *ADAPTER_FORMATS)


def add_command(
    commands: argparse._SubParsersAction, name: str, *, help: str, epilog: str
) -> argparse.ArgumentParser:
    """A sub-command whose ``--help`` shows ``help`` and the examples in ``epilog`` verbatim."""
    return commands.add_parser(
        name,
        help=help,
        description=help,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


CONTROL_HELP = (
    "what the actions command: position targets, per-step delta offsets or velocities "
    "(default: what the dataset declares; robosuite/robomimic HDF5 do, LeRobot does not, "
    "and undeclared means position). Under delta/velocity an all-zero or repeated command "
    "is holding still, not a frozen or zeroed fault"
)


def add_dataset_arguments(parser: argparse.ArgumentParser, *, control: bool = True) -> None:
    """PATH, --format, --action-key, --state-key and (with ``control``) --control."""
    parser.add_argument(
        "path", metavar="PATH", help="dataset directory or file, or a Hub id (org/name)"
    )
    parser.add_argument(
        "--format",
        choices=FORMATS,
        default="auto",
        help="dataset format (default: detect from the files)",
    )
    parser.add_argument(
        "--action-key", help="column/key/topic holding the actions (default: auto: action, actions)"
    )
    parser.add_argument(
        "--state-key",
        help="column/key/topic holding the state (default: auto: observation.state, state)",
    )
    if control:
        add_control_argument(parser)


def add_control_argument(parser: argparse.ArgumentParser) -> None:
    """--control (into ``args.dataset_control``): overrides ``DatasetSource.control``."""
    parser.add_argument("--control", dest="dataset_control", choices=CONTROLS, help=CONTROL_HELP)


def resolve_dataset_argument(args: argparse.Namespace) -> None:
    """Replace a Hub id in ``args.path`` by its local copy (downloading meta/ and data/).

    The one place every command's dataset argument is resolved (formats/hub.py), so
    ``user/dataset`` works wherever a path does; ``--root`` is used when the command has it.
    """
    from calibra_engine.formats.hub import resolve_dataset_path

    args.path = str(resolve_dataset_path(args.path, root=getattr(args, "root", None)))


def load_with_progress(args: argparse.Namespace, *, quiet: bool = False) -> EpisodeBatch:
    """Load the dataset named by ``args`` with a progress bar on stderr (if it is a terminal).

    A Hub id in ``args.path`` is resolved first (:func:`resolve_dataset_argument`).
    """
    from calibra_engine.formats.detect import load_dataset

    resolve_dataset_argument(args)
    show = not quiet and sys.stderr.isatty()
    options = {
        "format": args.format,
        "action_key": args.action_key,
        "state_key": args.state_key,
        "control": getattr(args, "dataset_control", None),
    }
    if not show:
        return load_dataset(args.path, **options)
    from rich.progress import Progress

    with Progress(transient=True) as progress:
        task = progress.add_task("loading", total=None)

        def report(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        return load_dataset(args.path, progress=report, **options)
