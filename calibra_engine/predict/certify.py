"""Certification: does a dataset meet every claim's reference expectation (and a minimum score)?

Each claim's falsification rule states what a clean reference dataset looks like
(e.g. "at most 10% of episodes flagged by this claim"). ``certify`` applies that rule to
the dataset under test: a claim *fails* when the dataset breaks it. An optional minimum
predicted score for a policy adds one more gate.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from calibra_engine.claims import ClaimSet
from calibra_engine.claims.profiles import claim_statistics

if TYPE_CHECKING:
    from calibra_engine.predict.api import Prediction
    from calibra_engine.reports import DiagnosticReport

__all__ = ["Certification", "ClaimCheck", "certify_report"]

_OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


@dataclass(frozen=True)
class ClaimCheck:
    """One claim's rule applied to the dataset under test."""

    claim_id: str
    confidence: str
    statistic: str
    value: float | None
    op: str
    limit: float
    passed: bool

    def reason(self) -> str:
        """One line for humans."""
        shown = "n/a" if self.value is None else f"{self.value:.4g}"
        verdict = "ok" if self.passed else "FAILED"
        return f"{self.statistic} = {shown} (needs {self.op} {self.limit:g}): {verdict}"


@dataclass(frozen=True)
class Certification:
    """Result of :func:`certify_report`; ``passed`` is what the exit code reports."""

    checks: tuple[ClaimCheck, ...]
    prediction: Prediction | None
    min_score: float | None

    @property
    def failed_claims(self) -> tuple[ClaimCheck, ...]:
        """Claims the dataset breaks."""
        return tuple(c for c in self.checks if not c.passed)

    @property
    def score_passed(self) -> bool:
        """True without a minimum score, else whether the predicted score reaches it."""
        if self.min_score is None or self.prediction is None:
            return True
        return self.prediction.score >= self.min_score

    @property
    def passed(self) -> bool:
        """No failed claim and the score gate (if any) met."""
        return not self.failed_claims and self.score_passed


def certify_report(
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    confidences: dict[str, str],
    prediction: Prediction | None = None,
    min_score: float | None = None,
) -> Certification:
    """Apply every claim's rule to ``report``; a statistic that cannot be measured passes.

    Parameters
    ----------
    report : DiagnosticReport
    claims : ClaimSet
    confidences : mapping of claim id to confidence name
    prediction : Prediction, optional
        Needed for ``min_score``.
    min_score : float, optional
        Minimum predicted score in [0, 100].
    """
    stats = claim_statistics(report, claims)
    checks = []
    for claim in claims:
        rule = claim.falsification
        value = stats[claim.id].get(rule["statistic"])
        measurable = value is not None and math.isfinite(value)
        checks.append(
            ClaimCheck(
                claim_id=claim.id,
                confidence=confidences.get(claim.id, "NOT VALIDATED"),
                statistic=rule["statistic"],
                value=value if measurable else None,
                op=rule["op"],
                limit=float(rule["value"]),
                passed=not measurable or _OPS[rule["op"]](value, rule["value"]),
            )
        )
    return Certification(tuple(checks), prediction, min_score)
