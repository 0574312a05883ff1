"""``calibra report``: a single self-contained offline HTML report."""

from __future__ import annotations

import argparse
import sys

from calibra_engine.cli._common import (
    add_command,
    add_dataset_arguments,
    load_with_progress,
    write_text_atomic,
)
from calibra_engine.cli._scoring import POLICY_CHOICES, add_class_argument

__all__ = ["register"]

HELP = "write a self-contained HTML report (opens offline, no server)"
EPILOG = """\
examples:
  calibra report assets/demo --html demo.html
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``report`` sub-command."""
    parser = add_command(commands, "report", help=HELP, epilog=EPILOG)
    add_dataset_arguments(parser)
    parser.add_argument("--html", required=True, metavar="OUT.html", help="file to write")
    add_class_argument(parser)
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--worst", type=int, default=10, help="worst episodes to list")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Audit, predict for every policy, render, write atomically."""
    from calibra_engine.audit import audit_batch
    from calibra_engine.claims import load_claims
    from calibra_engine.predict.api import claim_confidences, predict_report
    from calibra_engine.reports.html import render_html

    claims = load_claims()
    confidences = claim_confidences(claims)
    batch = load_with_progress(args)
    report = audit_batch(batch, claims=claims, rng=args.seed)
    predictions = [
        predict_report(
            report,
            policy=policy,
            dataset_class=args.dataset_class,
            claims=claims,
            confidences=confidences,
        )
        for policy in POLICY_CHOICES
    ]
    html = render_html(report, predictions=predictions, n_worst=args.worst)
    path = write_text_atomic(args.html, html)
    sys.stdout.write(f"wrote {path}\n")
    return 0
