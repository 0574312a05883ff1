"""``calibra outcomes``: list, export and import the recorded training outcomes."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command

__all__ = ["register"]

HELP = "list, export or import recorded training outcomes (JSONL)"
EPILOG = """\
examples:
  calibra outcomes list
  calibra outcomes export outcomes.jsonl
  calibra outcomes export rescued.jsonl --salvage   read what is readable from a damaged store
  calibra outcomes import outcomes.jsonl            bad lines are skipped and counted
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``outcomes`` sub-command."""
    parser = add_command(commands, "outcomes", help=HELP, epilog=EPILOG)
    parser.add_argument("action", choices=("list", "export", "import"))
    parser.add_argument("file", nargs="?", metavar="FILE.jsonl", help="for export/import")
    parser.add_argument("--json", action="store_true", help="list: print JSON lines")
    parser.add_argument(
        "--salvage", action="store_true", help="export: read a damaged store row by row"
    )
    parser.set_defaults(handler=run)


def _list(store: object, as_json: bool) -> None:
    outcomes = store.outcomes()
    if as_json:
        for o in outcomes:
            sys.stdout.write(json.dumps({"id": o.id, **o.to_json_dict()}, sort_keys=True) + "\n")
        return
    sys.stdout.write(f"{len(outcomes)} outcome(s) in {store.path}\n")
    for o in outcomes:
        sys.stdout.write(
            f"#{o.id}  {o.recorded_at}  {o.policy or '-':9s}  success {o.success:.2f}  "
            f"{o.dataset_path}  {o.note}\n"
        )


def run(args: argparse.Namespace) -> int:
    """Dispatch list / export / import."""
    from calibra_engine.errors import OptionError
    from calibra_engine.predict.exchange import export_jsonl, import_jsonl, salvage_jsonl
    from calibra_engine.predict.store import OutcomeStore

    store = OutcomeStore()
    if args.action == "list":
        _list(store, args.json)
        return 0
    if not args.file:
        raise OptionError(f"calibra outcomes {args.action} needs a FILE.jsonl argument")
    if args.action == "export" and args.salvage:
        n_saved, n_lost = salvage_jsonl(store, args.file)
        sys.stdout.write(f"salvaged {n_saved} outcome(s) to {args.file}; {n_lost} unreadable\n")
    elif args.action == "export":
        n = export_jsonl(store, args.file)
        sys.stdout.write(f"exported {n} outcome(s) to {args.file}\n")
    else:
        result = import_jsonl(store, args.file)
        sys.stdout.write(
            f"imported {result.n_imported} outcome(s) into {store.path}; "
            f"skipped {result.n_skipped} bad line(s)\n"
        )
        for reason in result.skipped:
            sys.stderr.write(f"  skipped {reason}\n")
    return 0
