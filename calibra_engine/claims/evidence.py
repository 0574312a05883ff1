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
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.claims import PROFILE_SCHEMA_VERSION, Claim, ClaimSet, Profile
from calibra_engine.errors import ClaimError

if TYPE_CHECKING:
    from calibra_engine.batch import EpisodeBatch
    from calibra_engine.reports import DiagnosticReport

__all__ = [
    "CONFIDENCE_CUTS",
    "CONFIDENCE_LEVELS",
    "ClaimEvidence",
    "Confidence",
    "Evidence",
    "build_profile",
    "check_ratio_rule",
    "claim_evidence",
    "claim_statistics",
    "confidence_from_counts",
    "data_fingerprint",
    "episode_values",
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


def episode_values(report: DiagnosticReport, metric: str) -> NDArray[np.float64]:
    """Per-episode values of ``metric`` from ``report.per_episode``.

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN where the report has no value.

    Raises
    ------
    ClaimError
        The report has no such per-episode metric.
    """
    if metric in report.per_episode:
        return np.asarray(report.per_episode[metric], dtype=np.float64)
    known = ", ".join(sorted(report.per_episode))
    raise ClaimError(f"claim metric '{metric}' is not a per-episode metric of the report: {known}")


def _finite_or_none(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def claim_statistics(report: DiagnosticReport, claims: ClaimSet) -> dict[str, dict[str, Any]]:
    """The statistics every claim's falsification rule may read, measured on one report.

    ``flagged_episode_rate`` is the fraction of episodes carrying at least one flag that
    cites the claim; ``dataset_mean`` / ``ci95_low`` / ``ci95_high`` come from the report's
    dataset-level metric (the per-episode mean, without a CI, when the report has none).
    ``threshold`` records the claim threshold in force, so a later threshold change marks
    the profile stale instead of silently reusing it.
    """
    n_episodes = len(report.episodes)
    out: dict[str, dict[str, Any]] = {}
    for claim in claims:
        n_flagged = sum(any(f.claim == claim.id for f in e.flags) for e in report.episodes)
        summary = report.metrics.get(claim.metric)
        if summary is not None:
            mean, (low, high) = summary.value, summary.ci95
        else:
            values = episode_values(report, claim.metric)
            finite = values[np.isfinite(values)]
            mean, low, high = (float(finite.mean()) if finite.size else None), None, None
        out[claim.id] = {
            "metric": claim.metric,
            "threshold": claim.threshold,
            "n_episodes": n_episodes,
            "n_flagged": int(n_flagged),
            "flagged_episode_rate": n_flagged / n_episodes if n_episodes else None,
            "dataset_mean": _finite_or_none(mean),
            "ci95_low": _finite_or_none(low),
            "ci95_high": _finite_or_none(high),
        }
    return out


def data_fingerprint(batch: EpisodeBatch) -> str:
    """``sha256:<hex>`` over the batch's offsets, actions, states and timestamps."""
    import hashlib

    digest = hashlib.sha256()
    for array in (batch.offsets, batch.action, batch.state, batch.timestamp_s):
        if array is not None:
            digest.update(str((array.dtype.str, array.shape)).encode())
            digest.update(np.ascontiguousarray(array).tobytes())
    return f"sha256:{digest.hexdigest()}"


def build_profile(
    batch: EpisodeBatch,
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    name: str,
    dataset_class: str = "real",
    control: str = "position",
    source_path: str | None = None,
) -> dict[str, Any]:
    """The JSON document of a reference profile (what ``calibra profile`` writes).

    Parameters
    ----------
    batch : EpisodeBatch
        The loaded dataset (for facts and the data fingerprint).
    report : DiagnosticReport
        Its audit report (with dataset-level metrics).
    claims : ClaimSet
        Claims whose statistics to record.
    name : str
        Profile name (file ``claims/profiles/<name>.json``).
    dataset_class : {"real", "sim", "scripted"}, default="real"
    control : {"position", "velocity"}, default="position"
    source_path : str, optional
        Path to record (relative to the shared datasets when profiling those).
    """
    from calibra_engine import __version__

    dataset = {
        "n_episodes": int(batch.n_episodes),
        "n_steps": int(batch.n_steps),
        "fps_hz": batch.fps_hz,
        "timestamps_synthesized": bool(batch.timestamps_synthesized),
        "n_action_dims": int(batch.action.shape[1]),
        "n_state_dims": 0 if batch.state is None else int(batch.state.shape[1]),
        "verdicts": report.verdict_counts(),
        "warnings": list(batch.warnings),
    }
    return {
        "schema_version": PROFILE_SCHEMA_VERSION,
        "name": name,
        "dataset_class": dataset_class,
        "control": control,
        "calibra_version": __version__,
        "data_fingerprint": data_fingerprint(batch),
        "source": {
            "format": batch.source.format,
            "version": batch.source.version,
            "path": source_path if source_path is not None else batch.source.path,
        },
        "dataset": dataset,
        "metrics": {k: m.to_dict() for k, m in report.metrics.items()},
        "claim_statistics": claim_statistics(report, claims),
        "seed": report.seed,
    }
