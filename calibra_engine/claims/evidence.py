"""Claim evidence: evaluate each claim's falsification rule on the reference profiles.

Evidence is never typed into a claim file. Every claim names one statistic of a reference
dataset (``flagged_episode_rate``, ``dataset_mean``, ``ci95_high``, ``ci95_low``), an operator
and a value; this module reads the committed profiles (``claims/profiles/*.json``, written
by ``calibra profile``), evaluates the rule on each and derives the confidence level.

Confidence cut points (documented in docs/claims.md). Let ``effective = n_supports -
2 * n_contradicts`` (one contradiction outweighs two supports):

=============  ==========
effective      level
=============  ==========
<= 0           NOT VALIDATED (0)
1-2            LOW (1)
3-4            MEDIUM (2)
5-7            HIGH (3)
>= 8           STRONG (4)
=============  ==========

A claim that any profile contradicts is capped at LOW until the contradiction is resolved
(the claim revised or retired, or the profile shown to be wrong): one reference dataset
breaking a claim is a finding, not noise to be outvoted.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from calibra_engine.claims.registry import Claim, ClaimSet, Profile
from calibra_engine.errors import ClaimError

__all__ = [
    "CONFIDENCE_CUTS",
    "CONFIDENCE_LEVELS",
    "ClaimEvidence",
    "Confidence",
    "Evidence",
    "check_ratio_rule",
    "claim_evidence",
    "confidence_from_counts",
    "evaluate_claim",
]

CONFIDENCE_LEVELS = ("NOT VALIDATED", "LOW", "MEDIUM", "HIGH", "STRONG")
# minimum effective support for LOW, MEDIUM, HIGH, STRONG
CONFIDENCE_CUTS = (1, 3, 5, 8)
CONTRADICTION_WEIGHT = 2
CONTRADICTED_CAP = 1  # LOW

_OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


@dataclass(frozen=True)
class Evidence:
    """One claim's falsification rule evaluated on one profile.

    ``outcome`` is ``supports``, ``contradicts`` or ``not_applicable``; ``value`` is the
    measured statistic (None when not applicable) and ``reason`` says why in words.
    """

    claim_id: str
    profile: str
    outcome: str
    value: float | None
    reason: str

    def to_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "profile": self.profile,
            "outcome": self.outcome,
            "value": self.value,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Confidence:
    """Confidence level derived from evidence counts."""

    level: int
    n_supports: int
    n_contradicts: int

    @property
    def name(self) -> str:
        """``NOT VALIDATED``, ``LOW``, ``MEDIUM``, ``HIGH`` or ``STRONG``."""
        return CONFIDENCE_LEVELS[self.level]

    @property
    def is_contradicted(self) -> bool:
        """True when at least one reference profile contradicts the claim."""
        return self.n_contradicts > 0

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class ClaimEvidence:
    """A claim with all its evidence and the derived confidence."""

    claim: Claim
    evidence: tuple[Evidence, ...]
    confidence: Confidence

    @property
    def n_not_applicable(self) -> int:
        """Profiles the claim's rule does not apply to."""
        return sum(e.outcome == "not_applicable" for e in self.evidence)

    def to_dict(self) -> dict[str, object]:
        """JSON form (what ``calibra claims --json`` prints)."""
        return {
            "id": self.claim.id,
            "axis": self.claim.axis,
            "metric": self.claim.metric,
            "threshold": self.claim.threshold,
            "direction": self.claim.direction,
            "confidence": self.confidence.name,
            "confidence_level": self.confidence.level,
            "n_supports": self.confidence.n_supports,
            "n_contradicts": self.confidence.n_contradicts,
            "n_not_applicable": self.n_not_applicable,
            "falsification": self.claim.falsification.get("rule", ""),
            "evidence": [e.to_dict() for e in self.evidence],
        }


def confidence_from_counts(n_supports: int, n_contradicts: int) -> Confidence:
    """Confidence level from evidence counts (cut points in the module docstring).

    Examples
    --------
    >>> confidence_from_counts(0, 0).name
    'NOT VALIDATED'
    >>> confidence_from_counts(5, 1).name  # effective 5 - 2 = 3, capped: contradicted
    'LOW'
    >>> confidence_from_counts(6, 0).name
    'HIGH'
    """
    effective = n_supports - CONTRADICTION_WEIGHT * n_contradicts
    level = sum(effective >= cut for cut in CONFIDENCE_CUTS)
    if n_contradicts > 0:
        level = min(level, CONTRADICTED_CAP)
    return Confidence(level, n_supports, n_contradicts)


def _not_applicable_reason(claim: Claim, profile: Profile) -> str | None:
    """Why ``claim`` says nothing about ``profile``, or None when it applies."""
    facts = profile.facts()
    if profile.dataset_class not in claim.applies_to["dataset_class"]:
        return f"claim applies to {claim.applies_to['dataset_class']}, not {profile.dataset_class}"
    for key, allowed in claim.falsification.get("applies_if", {}).items():
        if key == "min_episodes":
            if facts["n_episodes"] < allowed:
                return f"rule needs >= {allowed} episodes; profile has {facts['n_episodes']}"
            continue
        if key == "min_mean_episode_steps":
            mean_steps = facts["n_steps"] / max(facts["n_episodes"], 1)
            if mean_steps < allowed:
                return f"rule needs episodes of >= {allowed} steps on average; profile has {mean_steps:.1f}"
            continue
        if facts.get(key) not in allowed:
            return f"rule applies if {key} in {allowed}; profile has {facts.get(key)!r}"
    return None


def evaluate_claim(claim: Claim, profile: Profile) -> Evidence:
    """Evaluate ``claim``'s falsification rule on one reference profile.

    Parameters
    ----------
    claim : Claim
    profile : Profile

    Returns
    -------
    Evidence
        ``not_applicable`` when the claim or rule does not cover the profile (dataset class,
        ``applies_if``), when the profile lacks the statistic, or when the profile was
        computed with a different threshold than the claim has now (re-run ``calibra
        profile``); else ``supports`` when ``statistic op value`` holds, ``contradicts``
        when it does not.
    """
    rule = claim.falsification
    reason = _not_applicable_reason(claim, profile)
    if reason is not None:
        return Evidence(claim.id, profile.name, "not_applicable", None, reason)
    stats = profile.claim_statistics.get(claim.id)
    if stats is None:
        why = "profile has no statistics for this claim (re-run calibra profile)"
        return Evidence(claim.id, profile.name, "not_applicable", None, why)
    if stats.get("threshold") != claim.threshold:
        why = (
            f"profile measured with threshold {stats.get('threshold')}, claim now says "
            f"{claim.threshold} (re-run calibra profile)"
        )
        return Evidence(claim.id, profile.name, "not_applicable", None, why)
    value = stats.get(rule["statistic"])
    if value is None or not math.isfinite(value):
        why = f"{rule['statistic']} not measurable on this profile"
        return Evidence(claim.id, profile.name, "not_applicable", None, why)
    holds = _OPS[rule["op"]](value, rule["value"])
    outcome = "supports" if holds else "contradicts"
    verb = "holds" if holds else "FAILS"
    why = f"{rule['statistic']} = {value:.4g} {rule['op']} {rule['value']:g} {verb}"
    return Evidence(claim.id, profile.name, outcome, float(value), why)


def claim_evidence(claims: ClaimSet, profiles: Sequence[Profile]) -> dict[str, ClaimEvidence]:
    """Evidence and confidence of every claim, keyed by claim id (claim order kept).

    Parameters
    ----------
    claims : ClaimSet
    profiles : sequence of Profile
        Usually :func:`calibra_engine.claims.load_profiles`.
    """
    out: dict[str, ClaimEvidence] = {}
    for claim in claims:
        evidence = tuple(evaluate_claim(claim, p) for p in profiles)
        n_supports = sum(e.outcome == "supports" for e in evidence)
        n_contradicts = sum(e.outcome == "contradicts" for e in evidence)
        out[claim.id] = ClaimEvidence(
            claim, evidence, confidence_from_counts(n_supports, n_contradicts)
        )
    return out


def claim_confidences(
    claims: ClaimSet, profiles: Sequence[Profile] | None = None
) -> dict[str, str]:
    """Confidence name of every claim, recomputed from the reference profiles.

    ``profiles`` defaults to ``claims/profiles/*.json``; empty when there are none, so
    every claim is then ``NOT VALIDATED``.
    """
    from calibra_engine.claims import load_profiles

    profiles = load_profiles() if profiles is None else profiles
    return {cid: e.confidence.name for cid, e in claim_evidence(claims, profiles).items()}


def check_ratio_rule(claims: ClaimSet, profiles: Sequence[Profile]) -> Mapping[str, int]:
    """Enforce the ratio rule: active claims <= distinct profiled reference datasets.

    Profiles of the same data (equal ``data_fingerprint``) count once, so copying a profile
    does not buy room for another claim.

    Returns
    -------
    mapping
        ``n_claims`` and ``n_reference_datasets``.

    Raises
    ------
    ClaimError
        More active claims than distinct reference datasets.
    """
    n_claims = len(claims)
    n_datasets = len({p.data_fingerprint for p in profiles})
    if n_claims > n_datasets:
        raise ClaimError(
            f"ratio rule broken: {n_claims} active claims but only {n_datasets} distinct "
            f"profiled reference datasets; profile another dataset (calibra profile) or "
            f"retire a claim"
        )
    return {"n_claims": n_claims, "n_reference_datasets": n_datasets}
