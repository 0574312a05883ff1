"""Options and printing shared by the predictor sub-commands (predict, certify, report)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from calibra_engine.predict.api import Prediction

__all__ = ["POLICY_CHOICES", "add_class_argument", "add_policy_arguments", "format_prediction"]

POLICY_CHOICES = ("act", "diffusion", "bc-mlp", "vla")


def add_class_argument(parser: argparse.ArgumentParser) -> None:
    """--class real|sim|scripted."""
    parser.add_argument(
        "--class",
        dest="dataset_class",
        choices=("real", "sim", "scripted"),
        default="real",
        help="what produced the data (default real); scripted data is lightly penalized "
        "on smoothness",
    )


def add_policy_arguments(parser: argparse.ArgumentParser, *, policy_help: str) -> None:
    """--policy, --class, --weights."""
    parser.add_argument("--policy", choices=POLICY_CHOICES, help=policy_help)
    add_class_argument(parser)
    parser.add_argument(
        "--weights",
        default="latest",
        metavar="default|latest|VERSION",
        help="penalty weights: the claim files' defaults, the latest calibrated version "
        "(default; falls back to defaults), or a version number",
    )


def format_prediction(prediction: Prediction) -> str:
    """Every deduction with its claim id and confidence, then the blend and its matches."""
    p = prediction
    lines = [
        f"policy {p.policy or '(none: policy-neutral)'}  class {p.dataset_class}  "
        f"weights {p.weights_source}",
        "  start 100.0",
    ]
    for d in p.deductions:
        lines.append(f"  -{d.points:5.1f}  {d.claim_id} [{d.confidence}]  {d.reason()}")
    lines.append(f"  heuristic score {p.heuristic_score:.1f}")
    blend = p.blend
    if blend.matches:
        lines.append(
            f"  blended with {len(blend.matches)} recorded outcome(s): empirical "
            f"{blend.empirical_score:.1f} at weight {blend.empirical_weight:.0%}"
        )
        for m in blend.matches:
            note = f"  {m.note}" if m.note else ""
            lines.append(
                f"    outcome #{m.outcome_id}: success {m.success:.2f}, distance "
                f"{m.distance:.3f}, weight {m.weight:.2f}  {m.dataset_path}{note}"
            )
    else:
        lines.append("  no recorded outcomes to blend (calibra predict --record-outcome)")
    lines.append(f"predicted score: {p.score:.1f} / 100")
    return "\n".join(lines)
