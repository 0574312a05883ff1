"""``calibra outcomes``: list, export and import the recorded training outcomes."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command

__all__ = ["register"]

HELP = "list (predicted vs observed, with the error), export or import recorded outcomes"
EPILOG = """\
examples:
  calibra outcomes list                             predicted score, observed success, error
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
    from calibra_engine.predict.predictions import recorded_predictions

    outcomes = store.outcomes()
    used = {o.prediction_id for o in outcomes if o.prediction_id is not None}
    waiting = [p for p in recorded_predictions(store) if p.id not in used]
    if as_json:
        for o in outcomes:
            record = {"id": o.id, **o.to_json_dict(), "error": o.error}
            sys.stdout.write(json.dumps(record, sort_keys=True) + "\n")
        return
    sys.stdout.write(f"{len(outcomes)} outcome(s) in {store.path}\n")
    if outcomes:
        sys.stdout.write(
            "   id  recorded             policy     predicted  observed   error  dataset  note\n"
        )
    for o in outcomes:
        predicted = "-" if o.predicted_score is None else f"{o.predicted_score:.1f}"
        error = "-" if o.error is None else f"{o.error:+.1f}"
        sys.stdout.write(
            f"{'#' + str(o.id):>5}  {o.recorded_at[:19]:19s}  {o.policy or '-':9s}  "
            f"{predicted:>9}  {100 * o.success:8.1f}  {error:>6}  {o.dataset_path}  {o.note}\n"
        )
    errors = [abs(o.error) for o in outcomes if o.error is not None]
    if errors:
        sys.stdout.write(
            f"mean absolute error of the predictions: {sum(errors) / len(errors):.1f} score "
            f"points over {len(errors)} outcome(s) (predicted - 100 x observed success)\n"
        )
    if waiting:
        sys.stdout.write(f"{len(waiting)} recorded prediction(s) without an outcome yet:\n")
        for p in waiting:
            sys.stdout.write(
                f"{'p' + str(p.id):>5}  {p.recorded_at[:19]:19s}  {p.policy or '-':9s}  "
                f"{p.score:9.1f}  {p.dataset_path}  {p.note}\n"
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
