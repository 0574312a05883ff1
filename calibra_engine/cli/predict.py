"""``calibra predict``: predicted training success per policy family, with every deduction."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command, add_dataset_arguments, load_with_progress
from calibra_engine.cli._scoring import POLICY_CHOICES, add_policy_arguments, format_prediction

__all__ = ["register"]

HELP = "predict training success for a policy family (rubric + recorded outcomes)"
EPILOG = """\
examples:
  calibra predict assets/demo --policy act
  calibra predict assets/demo                       all four policy families
  calibra predict mydata --policy diffusion --json
  calibra predict mydata --policy act --record      store the prediction before training
  calibra predict mydata --policy act --record-outcome 0.82 --note "ACT 50k steps"
                                                    after training: stored next to the
                                                    score predicted by --record
  calibra outcomes list                             predicted vs observed, and the error

The outcome store is $CALIBRA_HOME/outcomes.sqlite (default ~/.calibra).
A warning is printed while the ratio rule (active claims <= profiled datasets) is broken.
exit codes: 0 ok, 2 the dataset or an option is unusable.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``predict`` sub-command."""
    parser = add_command(commands, "predict", help=HELP, epilog=EPILOG)
    add_dataset_arguments(parser)
    add_policy_arguments(parser, policy_help="policy family (default: all four)")
    parser.add_argument("--k", type=int, default=5, help="nearest outcomes to blend (default 5)")
    parser.add_argument("--json", action="store_true", help="print the prediction(s) as JSON")
    parser.add_argument(
        "--record-outcome",
        type=float,
        metavar="SUCCESS",
        help="store the observed success rate in [0, 1] for this dataset (and --policy)",
    )
    parser.add_argument(
        "--record",
        action="store_true",
        help="store the prediction (score, fingerprint, policy, rubric version) in the "
        "outcome store, to compare with the outcome recorded after training",
    )
    parser.add_argument("--note", default="", help="free text stored with --record(-outcome)")
    parser.set_defaults(handler=run)


def _report_outcome(outcome: object, store: object) -> None:
    observed = f"{outcome.success:g} ({100 * outcome.success:.1f} points)"
    if outcome.prediction_id is not None:
        source = f"prediction #{outcome.prediction_id} (recorded with --record)"
    else:
        source = "this run's prediction (no earlier --record for this data and policy)"
    sys.stderr.write(
        f"recorded outcome #{outcome.id}: observed {observed}; predicted "
        f"{outcome.predicted_score:.1f} by {source}; error {outcome.error:+.1f} points; "
        f"in {store.path}\n"
    )


def run(args: argparse.Namespace) -> int:
    """Load, predict (one code path with the Python API), print; optionally record."""
    from calibra_engine.claims import load_claims
    from calibra_engine.predict.api import (
        claim_confidences,
        predict_policies,
        record_outcome,
        record_prediction,
    )
    from calibra_engine.predict.certify import ratio_rule_problem
    from calibra_engine.predict.store import OutcomeStore, validate_success

    if args.record_outcome is not None:
        validate_success(args.record_outcome)  # before the (slow) load
    claims = load_claims()
    problem = ratio_rule_problem(claims)
    if problem:
        sys.stderr.write(f"calibra: warning: {problem}\n")
    confidences = claim_confidences(claims)
    store = OutcomeStore()
    batch = load_with_progress(args, quiet=args.json)
    recording = args.record_outcome is not None
    policies = [args.policy] if args.policy or recording else list(POLICY_CHOICES)
    predictions = predict_policies(
        batch,
        policies=policies,
        dataset_class=args.dataset_class,
        claims=claims,
        confidences=confidences,
        store=store,
        weights=args.weights,
        k=args.k,
    )
    if args.json:
        documents = [p.to_dict() for p in predictions]
        sys.stdout.write(json.dumps(documents[0] if args.policy else documents, indent=2) + "\n")
    else:
        sys.stdout.write("\n\n".join(format_prediction(p) for p in predictions) + "\n")
    if args.record:
        for p in predictions:
            row = record_prediction(p, store=store, note=args.note)
            sys.stderr.write(
                f"recorded prediction #{row} ({p.policy or 'policy-neutral'}: {p.score:.1f}; "
                f"{p.rubric_version}) in {store.path}\n"
            )
    if recording:
        outcome = record_outcome(predictions[0], args.record_outcome, store=store, note=args.note)
        _report_outcome(outcome, store)
    return 0
