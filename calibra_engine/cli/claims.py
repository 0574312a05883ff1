"""``calibra claims``: every claim with its evidence counts and derived confidence."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command

__all__ = ["register"]

HELP = "list claims with evidence (recomputed from the reference profiles) and confidence"
EPILOG = """\
examples:
  calibra claims
  calibra claims --verbose     every profile's evidence line
  calibra claims --json

Confidence: effective = supports - 2 x contradicts; NOT VALIDATED <= 0 < LOW (1-2) <
MEDIUM (3-4) < HIGH (5-7) < STRONG (>= 8); a contradicted claim is capped at LOW and
printed loudly.
exit codes: 0 listed, 2 a claim/profile file is malformed or the ratio rule is broken.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``claims`` sub-command."""
    parser = add_command(commands, "claims", help=HELP, epilog=EPILOG)
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--verbose", "-v", action="store_true", help="show every evidence line")
    parser.set_defaults(handler=run)


def _print(evidence: dict, ratio: dict, *, verbose: bool) -> None:
    from rich.console import Console
    from rich.markup import escape

    console = Console(highlight=False, soft_wrap=True)
    console.print(
        f"{ratio['n_claims']} active claims, {ratio['n_reference_datasets']} profiled "
        f"reference datasets (ratio rule: claims <= datasets)"
    )
    for item in evidence.values():
        c = item.confidence
        style = "bold red" if c.is_contradicted else ""
        line = (
            f"{item.claim.id:42s} {c.name:13s} supports {c.n_supports:2d}  "
            f"contradicts {c.n_contradicts:2d}  n/a {item.n_not_applicable:2d}"
        )
        console.print(f"[{style}]{line}[/]" if style else line)
        for e in item.evidence:
            if e.outcome == "contradicts":
                console.print(f"[bold red]  !! CONTRADICTED by {e.profile}: {escape(e.reason)}[/]")
            elif verbose:
                console.print(f"     {e.outcome:14s} {e.profile}: {escape(e.reason)}")
    n_bad = sum(item.confidence.is_contradicted for item in evidence.values())
    if n_bad:
        console.print(
            f"[bold red]{n_bad} claim(s) contradicted by reference data: revise or retire "
            f"them (do not tune thresholds to hide it)[/]"
        )


def run(args: argparse.Namespace) -> int:
    """Load claims and profiles, recompute evidence, check the ratio rule, print."""
    from calibra_engine.claims import load_claims, load_profiles
    from calibra_engine.claims.evidence import check_ratio_rule, claim_evidence

    claims = load_claims()
    profiles = load_profiles()
    ratio = check_ratio_rule(claims, profiles)
    evidence = claim_evidence(claims, profiles)
    if args.json:
        document = {**ratio, "claims": [e.to_dict() for e in evidence.values()]}
        sys.stdout.write(json.dumps(document, indent=2) + "\n")
    else:
        _print(evidence, ratio, verbose=args.verbose)
    return 0
