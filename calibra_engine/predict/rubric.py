"""The transparent rubric: start at 100, deduct a penalty per claim metric past its policy threshold.

For policy ``p`` and claim ``c`` the claim file's ``policy_penalties`` give a threshold
``t[c, p]`` (the claim's own threshold when omitted) and a weight ``w[c, p]`` in score
points. The penalty feature is

    x[c] = (fraction of episodes whose metric is past t[c, p]) * class_scale[c, class]

(``class_scale`` lightens, e.g., smoothness penalties for scripted data), the deduction is
``w[c, p] * x[c]`` and the heuristic score is ``max(0, 100 - sum of deductions)``. Being
linear in the weights, the rubric can be refitted from recorded outcomes (calibrate.py).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from calibra_engine.claims import Claim, ClaimSet
from calibra_engine.claims.profiles import episode_values
from calibra_engine.errors import OptionError
from calibra_engine.predict.store import POLICIES
from calibra_engine.reports import DiagnosticReport

__all__ = [
    "DATASET_CLASSES",
    "RUBRIC_VERSION",
    "Deduction",
    "check_policy",
    "default_weights",
    "penalty_features",
    "policy_threshold",
    "rubric_version",
    "score_rubric",
]

DATASET_CLASSES = ("real", "sim", "scripted")
# the scoring formula (module docstring); bump it when the formula changes
RUBRIC_VERSION = "1"


def rubric_version(claims: ClaimSet, weights_source: str) -> str:
    """``rubric 1, weights v3, claims 1a2b3c4d``: what a score was computed with.

    The claims part is a digest of every claim's id, metric, thresholds, direction and
    ``policy_penalties``, so a prediction made under other claim files is recognisable.
    """
    import hashlib
    import json

    parts = [
        [c.id, c.metric, c.threshold, c.fail_threshold, c.direction, c.policy_penalties]
        for c in sorted(claims, key=lambda c: c.id)
    ]
    digest = hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()
    return f"rubric {RUBRIC_VERSION}, weights {weights_source}, claims {digest[:8]}"


@dataclass(frozen=True)
class Deduction:
    """One rubric line: a claim metric past its policy-conditioned threshold."""

    claim_id: str
    confidence: str
    metric: str
    direction: str
    threshold: float
    n_past: int
    n_episodes: int
    class_scale: float
    weight: float

    @property
    def past_rate(self) -> float:
        """Fraction of episodes past the threshold."""
        return self.n_past / self.n_episodes if self.n_episodes else 0.0

    @property
    def points(self) -> float:
        """Score points deducted: ``weight * past_rate * class_scale``."""
        return self.weight * self.past_rate * self.class_scale

    def reason(self) -> str:
        """One line for humans."""
        side = ">" if self.direction == "max" else "<"
        scale = f" x class scale {self.class_scale:g}" if self.class_scale != 1 else ""
        return (
            f"{self.n_past}/{self.n_episodes} episodes with {self.metric} {side} "
            f"{self.threshold:g}: {self.weight:g} x {self.past_rate:.3f}{scale} "
            f"= -{self.points:.1f}"
        )

    def to_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "claim": self.claim_id,
            "confidence": self.confidence,
            "metric": self.metric,
            "direction": self.direction,
            "threshold": self.threshold,
            "n_past": self.n_past,
            "n_episodes": self.n_episodes,
            "past_rate": self.past_rate,
            "class_scale": self.class_scale,
            "weight": self.weight,
            "points": self.points,
            "reason": self.reason(),
        }


def check_policy(policy: str | None, dataset_class: str = "real") -> None:
    """Raise OptionError for an unknown policy family or dataset class."""
    if policy is not None and policy not in POLICIES:
        raise OptionError(f"policy must be one of {', '.join(POLICIES)}; got '{policy}'")
    if dataset_class not in DATASET_CLASSES:
        raise OptionError(
            f"dataset class must be one of {', '.join(DATASET_CLASSES)}; got '{dataset_class}'"
        )


def _policy_entry(claim: Claim, policy: str | None) -> Mapping[str, float]:
    per_policy = claim.policy_penalties.get("per_policy", {})
    if policy is None:  # policy-neutral: the claim's own threshold, mean weight
        weights = [e["weight"] for e in per_policy.values()]
        return {"weight": float(np.mean(weights)) if weights else 0.0}
    return per_policy.get(policy, {"weight": 0.0})


def policy_threshold(claim: Claim, policy: str | None) -> float:
    """The threshold the rubric uses for ``claim`` under ``policy``."""
    return float(_policy_entry(claim, policy).get("threshold", claim.threshold))


def default_weights(claims: ClaimSet, policy: str | None) -> dict[str, float]:
    """Penalty weight (score points) of every claim for ``policy``, from the claim files."""
    return {c.id: float(_policy_entry(c, policy)["weight"]) for c in claims}


def _class_scale(claim: Claim, dataset_class: str) -> float:
    return float(claim.policy_penalties.get("dataset_class_scale", {}).get(dataset_class, 1.0))


def _past_counts(report: DiagnosticReport, claim: Claim, policy: str | None) -> tuple[int, int]:
    values = episode_values(report, claim.metric)
    threshold = policy_threshold(claim, policy)
    past = claim.exceeds(values, threshold)  # NaN compares False: no value, no penalty
    return int(np.count_nonzero(past)), int(values.size)


def penalty_features(
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    policy: str | None,
    dataset_class: str = "real",
) -> dict[str, float]:
    """Penalty feature ``x[c]`` of every claim (see module docstring), in [0, 1].

    Claims whose metric the report lacks (no gripper channel) get 0.
    """
    features = {}
    for claim in claims:
        if claim.metric not in report.per_episode:
            features[claim.id] = 0.0
            continue
        n_past, n_episodes = _past_counts(report, claim, policy)
        rate = n_past / n_episodes if n_episodes else 0.0
        features[claim.id] = rate * _class_scale(claim, dataset_class)
    return features


def score_rubric(
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    policy: str | None,
    dataset_class: str = "real",
    weights: Mapping[str, float] | None = None,
    confidences: Mapping[str, str] | None = None,
) -> tuple[float, tuple[Deduction, ...]]:
    """Heuristic score in [0, 100] and every non-zero deduction, largest first.

    Parameters
    ----------
    report : DiagnosticReport
    claims : ClaimSet
    policy : {"act", "diffusion", "bc-mlp", "vla"} or None
        None: policy-neutral (claim thresholds, mean weight over policies).
    dataset_class : {"real", "sim", "scripted"}, default="real"
    weights : mapping of claim id to float, optional
        Calibrated weights; claims missing from it keep their default weight.
    confidences : mapping of claim id to str, optional
        Confidence names to print with each deduction (``NOT VALIDATED`` when absent).

    Raises
    ------
    OptionError
        Unknown policy or dataset class.
    """
    check_policy(policy, dataset_class)
    used = default_weights(claims, policy) | dict(weights or {})
    confidences = confidences or {}
    deductions = []
    for claim in claims:
        if claim.metric not in report.per_episode or used.get(claim.id, 0.0) <= 0:
            continue
        n_past, n_episodes = _past_counts(report, claim, policy)
        if n_past == 0:
            continue
        deduction = Deduction(
            claim_id=claim.id,
            confidence=confidences.get(claim.id, "NOT VALIDATED"),
            metric=claim.metric,
            direction=claim.direction,
            threshold=policy_threshold(claim, policy),
            n_past=n_past,
            n_episodes=n_episodes,
            class_scale=_class_scale(claim, dataset_class),
            weight=used[claim.id],
        )
        if deduction.points > 0:
            deductions.append(deduction)
    deductions.sort(key=lambda d: (-d.points, d.claim_id))
    score = max(0.0, 100.0 - sum(d.points for d in deductions))
    return score, tuple(deductions)
