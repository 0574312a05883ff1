"""Predicted training success for the policy dropdown, as panel Markdown."""

from __future__ import annotations

from functools import lru_cache

from calibra_engine.errors import CalibraError
from calibra_engine.reports import DiagnosticReport

__all__ = ["POLICIES", "prediction_markdown"]

POLICIES = ("act", "diffusion", "bc-mlp", "vla")


@lru_cache(maxsize=1)
def _confidences() -> dict[str, str]:
    """Claim confidences, recomputed from the reference profiles once per process."""
    from calibra_engine.claims import load_claims
    from calibra_engine.predict import claim_confidences

    return claim_confidences(load_claims())


def prediction_markdown(report: DiagnosticReport, policy: str, *, n_deductions: int = 3) -> str:
    """Score 0–100 for ``policy`` and its ``n_deductions`` largest deductions, as Markdown.

    Returns "predictor not available" when ``calibra_engine.predict`` is missing; a
    :class:`CalibraError` from the predictor (e.g. an unreadable outcome store) is shown as
    text rather than raised, so the panel stays usable.
    """
    try:
        from calibra_engine.predict import predict_report
    except ImportError:
        return "**Predicted score:** predictor not available"
    try:
        prediction = predict_report(report, policy=policy, confidences=_confidences())
    except CalibraError as err:
        return f"**Predicted score:** unavailable — {err}"
    lines = [f"**Predicted score ({policy}): {prediction.score:.0f} / 100**"]
    worst = sorted(prediction.deductions, key=lambda d: -d.points)[:n_deductions]
    lines += [f"- −{d.points:.1f} `{d.claim_id}` ({d.confidence}): {d.reason()}" for d in worst]
    if not worst:
        lines.append("- no deductions")
    return "\n".join(lines)
