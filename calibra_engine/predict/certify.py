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

__all__ = ["Certification", "ClaimCheck", "certify_report", "ratio_rule_problem"]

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
    ratio_problem: str | None = None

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
        """No failed claim, the ratio rule holding, and the score gate (if any) met."""
        return not self.failed_claims and self.ratio_problem is None and self.score_passed


def ratio_rule_problem(claims: ClaimSet, profiles: object = None) -> str | None:
    """Why the ratio rule (active claims <= profiled reference datasets) is broken, or None.

    ``profiles`` defaults to the claims directory's ``profiles/``. ``predict`` and ``audit``
    print this as a warning; ``certify`` fails on it: certifying against claims with too
    little evidence behind them would certify nothing.
    """
    from calibra_engine.claims import load_profiles
    from calibra_engine.claims.evidence import check_ratio_rule
    from calibra_engine.errors import ClaimError

    try:
        check_ratio_rule(claims, load_profiles() if profiles is None else profiles)
    except ClaimError as err:
        return str(err)
    return None


def certify_report(
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    confidences: dict[str, str],
    prediction: Prediction | None = None,
    min_score: float | None = None,
    ratio_problem: str | None = None,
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
    ratio_problem : str, optional
        :func:`ratio_rule_problem`'s message; the certification fails while it is set.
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
    return Certification(tuple(checks), prediction, min_score, ratio_problem)
