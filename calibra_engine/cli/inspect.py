"""``calibra inspect``: viser control panel plus a Rerun view of a dataset (loopback only)."""

from __future__ import annotations

import argparse

from calibra_engine.cli._common import (
    FORMATS,
    add_command,
    add_control_argument,
    resolve_dataset_argument,
)

__all__ = ["DEFAULT_PORT", "DEFAULT_RERUN_PORT", "register"]

DEFAULT_PORT = 8080
DEFAULT_RERUN_PORT = 9090

HELP = "inspect a dataset visually: control panel + Rerun viewer in the browser"
EPILOG = """\
examples:
  calibra inspect                        the embedded demo dataset (assets/demo)
  calibra inspect path/to/lerobot_dataset --port 8081
  calibra inspect data.hdf5 --save triage.rrd        write the views to a file and exit
  calibra inspect mydata --connect rerun+http://127.0.0.1:9876/proxy
  calibra inspect --watch ~/lerobot_data/my_task      live: new episodes appear as they are saved

The panel (viser) listens on --host:--port, the Rerun web viewer on --host:--rerun-port and
its gRPC server on --rerun-port + 1. Both bind 127.0.0.1 by default. A default port that
is taken falls back to the next free one (the terminal says so); a port given with --port or
--rerun-port that is taken is an error (exit 2). Ctrl-C stops both, and the viewer process
ends with calibra however calibra ends.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``inspect`` sub-command."""
    parser = add_command(commands, "inspect", help=HELP, epilog=EPILOG)
    parser.add_argument(
        "path",
        metavar="PATH",
        nargs="?",
        help="dataset directory, file or Hub id user/name (default: the demo)",
    )
    parser.add_argument("--format", choices=FORMATS, default="auto", help="dataset format")
    parser.add_argument("--action-key", help="column/key/topic holding the actions")
    parser.add_argument("--state-key", help="column/key/topic holding the state")
    add_control_argument(parser)
    parser.add_argument(
        "--port",
        type=int,
        help=f"panel port (default {DEFAULT_PORT}, or the next free one; a given port must be free)",
    )
    parser.add_argument(
        "--rerun-port",
        type=int,
        help=f"Rerun web viewer port; gRPC uses the next port (default {DEFAULT_RERUN_PORT}, "
        "or the next free pair)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    parser.add_argument("--no-open", action="store_true", help="do not open a browser")
    parser.add_argument("--save", metavar="FILE.rrd", help="write the views to an .rrd and exit")
    parser.add_argument(
        "--connect", metavar="URL", help="stream to a running Rerun viewer instead of serving one"
    )
    parser.add_argument(
        "--watch",
        metavar="DIR",
        help="live mode: show each episode of DIR as soon as it is saved (as calibra watch)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Serve the inspector until Ctrl-C, or write ``--save``."""
    from calibra_engine.errors import OptionError
    from inspector.app import InspectorApp, demo_or, serve_inspector, write_recording
    from inspector.session import default_planner

    for name in ("port", "rerun_port"):
        value = getattr(args, name)
        if value is not None and not 1 <= value <= 65534:
            flag = "--" + name.replace("_", "-")
            raise OptionError(f"{flag} must be a port in 1..65534; got {value}")
    options = {
        "format": args.format,
        "action_key": args.action_key,
        "state_key": args.state_key,
        "control": args.dataset_control,
    }
    if args.watch is not None:
        return _run_live(args, options)
    if args.path is not None:
        resolve_dataset_argument(args)  # a Hub id becomes its local copy, as for every command
    path = demo_or(args.path)
    planner = default_planner()
    if args.save:
        written = write_recording(path, args.save, planner=planner, load_options=options)
        print(f"calibra inspect: wrote {written} (open it with: rerun {written})")
        return 0
    app = InspectorApp(
        path, host=args.host, connect=args.connect, planner=planner, load_options=options,
        **_ports(args),
    )  # fmt: skip
    return serve_inspector(app, open_browser=not args.no_open)


def _run_live(args: argparse.Namespace, options: dict) -> int:
    """``--watch DIR``: serve the inspector on the episodes of DIR as they are recorded."""
    from calibra_engine.errors import OptionError
    from calibra_engine.watch import Watcher
    from inspector.app import InspectorApp, serve_inspector

    if args.path is not None or args.save:
        given = f"PATH {args.path!r}" if args.path is not None else f"--save {args.save}"
        raise OptionError(f"--watch DIR shows a directory being recorded; found {given} as well")
    watcher = Watcher(args.watch, **options)  # DatasetError (exit 2) when DIR is not a directory
    app = InspectorApp(
        args.watch, host=args.host, connect=args.connect, planner=None, watcher=watcher,
        **_ports(args),
    )  # fmt: skip
    return serve_inspector(app, open_browser=not args.no_open)


def _ports(args: argparse.Namespace) -> dict:
    """InspectorApp's port arguments: the given ports (explicit) or the defaults (may move)."""
    return {
        "port": DEFAULT_PORT if args.port is None else args.port,
        "explicit_port": args.port is not None,
        "rerun_port": DEFAULT_RERUN_PORT if args.rerun_port is None else args.rerun_port,
        "explicit_rerun_port": args.rerun_port is not None,
    }
