"""``calibra certify``: pass/fail a dataset against every claim (and a minimum score)."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command, add_dataset_arguments, load_with_progress
from calibra_engine.cli._scoring import add_policy_arguments

__all__ = ["register"]

HELP = "certify a dataset: exit 0 when it meets every claim, 1 when a claim fails"
EPILOG = """\
examples:
  calibra certify mydata
  calibra certify mydata --policy act --min-score 70

A claim fails when the dataset breaks the claim's own reference rule (e.g. more than 10%
of episodes flagged by it). Certification also fails while the ratio rule is broken
(more active claims than profiled reference datasets: the claims lack evidence).
exit codes: 0 pass, 1 fail (the failed claims are listed), 2 error.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``certify`` sub-command."""
    parser = add_command(commands, "certify", help=HELP, epilog=EPILOG)
    add_dataset_arguments(parser)
    add_policy_arguments(parser, policy_help="policy family for --min-score")
    parser.add_argument("--min-score", type=float, help="minimum predicted score (0-100)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Audit, apply each claim's rule, optionally predict; exit 0 pass / 1 fail."""
    from calibra_engine.claims import load_claims
    from calibra_engine.errors import OptionError
    from calibra_engine.predict.api import audit_for_prediction, claim_confidences, predict_report
    from calibra_engine.predict.certify import certify_report, ratio_rule_problem

    if args.min_score is not None and not (0 <= args.min_score <= 100):
        raise OptionError(f"--min-score must be in [0, 100]; got {args.min_score}")
    if args.min_score is not None and args.policy is None:
        raise OptionError("--min-score needs --policy (the score is per policy family)")
    claims = load_claims()
    problem = ratio_rule_problem(claims)
    if problem:
        sys.stderr.write(f"calibra: warning: {problem}; certification fails\n")
    confidences = claim_confidences(claims)
    batch = load_with_progress(args, quiet=args.json)
    report = audit_for_prediction(batch, claims)
    prediction = None
    if args.policy:
        prediction = predict_report(
            report,
            policy=args.policy,
            dataset_class=args.dataset_class,
            claims=claims,
            confidences=confidences,
            weights=args.weights,
        )
    result = certify_report(
        report,
        claims,
        confidences=confidences,
        prediction=prediction,
        min_score=args.min_score,
        ratio_problem=problem,
    )
    if args.json:
        document = {
            "passed": result.passed,
            "failed_claims": [c.claim_id for c in result.failed_claims],
            "checks": [{"claim": c.claim_id, "reason": c.reason()} for c in result.checks],
            "score": None if prediction is None else prediction.score,
            "min_score": args.min_score,
            "ratio_rule": problem or "holds",
        }
        sys.stdout.write(json.dumps(document, indent=2) + "\n")
    else:
        if problem:
            sys.stdout.write(f"FAILED ratio rule: {problem}\n")
        for c in result.failed_claims:
            sys.stdout.write(f"FAILED {c.claim_id} [{c.confidence}]: {c.reason()}\n")
        if prediction is not None:
            gate = "" if args.min_score is None else f" (needs >= {args.min_score:g})"
            sys.stdout.write(f"predicted score ({args.policy}): {prediction.score:.1f}{gate}\n")
        n_ok = len(result.checks) - len(result.failed_claims)
        verdict = "PASS" if result.passed else "FAIL"
        sys.stdout.write(f"{verdict}: {n_ok}/{len(result.checks)} claims met\n")
    return 0 if result.passed else 1
