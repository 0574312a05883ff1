"""Verdicts: turn per-episode metrics into flags citing claims, then PASS / WARN / FAIL."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping

import numpy as np

from calibra_engine.audit.episode_metrics import EpisodeMetrics
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import Check, Claim, ClaimSet
from calibra_engine.errors import ClaimError
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.reports import VERDICT_RANK, EpisodeResult, Flag

__all__ = ["FLAG_KIND", "episode_verdicts", "fill_advice"]

# metric a claim or check thresholds -> the flag kind users see
FLAG_KIND = {
    "jitter_cv": "timestamp_jitter",
    "n_missing_steps": "dropped_frames",
    "n_non_monotonic": "non_monotonic_timestamps",
    "jerk_spike_rate": "jerk_spikes",
    "velocity_discontinuity_rate": "velocity_discontinuity",
    "short_episode": "short_episode",
    "truncated": "truncated",
    "idle_rate": "idle",
    "n_non_finite_steps": "non_finite",
    "frozen_rate": "frozen_block",
    "zeroed_rate": "zeroed_block",
    "n_dead_dims": "dead_dimension",
    "near_duplicate_distance": "near_duplicate",
    "is_exact_duplicate": "exact_duplicate",
}


# a flag kind -> the kind it always implies (an exact copy is also a near copy, a zeroed
# block is also a frozen one)
_IMPLIED = {"exact_duplicate": "near_duplicate", "zeroed_block": "frozen_block"}


class _KeepMissing(dict):
    def __missing__(self, key: str) -> str:
        return "{" + key + "}"


def fill_advice(template: str, **fields: object) -> str:
    """A claim's advice template filled with ``fields``; unknown fields stay ``{name}``."""
    try:
        return template.format_map(_KeepMissing(fields))
    except (ValueError, TypeError):  # a numeric format spec applied to a missing field
        return template


def _ranges_by_episode(ranges: StepRanges | None) -> dict[int, list[tuple[int, int]]]:
    grouped: dict[int, list[tuple[int, int]]] = defaultdict(list)
    if ranges is None:
        return grouped
    for position, start, stop in zip(
        ranges.episode_position.tolist(),
        ranges.start_step.tolist(),
        ranges.stop_step.tolist(),
        strict=True,
    ):
        grouped[position].append((start, stop))
    return grouped


def _context(metrics: EpisodeMetrics, batch: EpisodeBatch, position: int) -> dict[str, object]:
    values = metrics.values
    start_s, end_s = values["idle_start_s"][position], values["idle_end_s"][position]
    twin = int(metrics.duplicate_of[position])
    return {
        "length": int(batch.lengths[position]),
        "where": "start" if start_s >= end_s else "end",
        "idle_s": float(max(start_s, end_s)),
        "duplicate_of": int(batch.episode_index[twin]) if twin >= 0 else "?",
    }


def _claim_flags(
    item: Claim | Check, metrics: EpisodeMetrics, batch: EpisodeBatch, confidence: str
) -> dict[int, Flag]:
    if item.metric not in metrics.values:
        if item.metric in ("contact_density", "grasp_event_rate"):
            return {}  # no gripper channel: nothing to threshold
        raise ClaimError(f"claim {item.id} thresholds unknown metric '{item.metric}'")
    values = metrics.values[item.metric]
    if isinstance(item, Claim):
        with np.errstate(invalid="ignore"):
            hit = values > item.threshold if item.direction == "max" else values < item.threshold
    else:
        hit = values > 0
    kind = FLAG_KIND.get(item.metric, item.metric)
    steps = _ranges_by_episode(metrics.ranges.get(kind))
    flags = {}
    for position in np.flatnonzero(hit).tolist():
        value = float(values[position])
        threshold = item.threshold if isinstance(item, Claim) else 0.0
        severity = item.severity
        fail_threshold = getattr(item, "fail_threshold", None)
        if fail_threshold is not None and item.exceeds(value, fail_threshold):
            severity = "FAIL"
        context = _context(metrics, batch, position)
        message = fill_advice(
            item.advice, value=value, threshold=threshold, fail_threshold=fail_threshold, **context
        )
        flags[position] = Flag(
            kind=kind,
            episode_index=int(batch.episode_index[position]),
            severity=severity,
            value=value,
            threshold=threshold,
            claim=item.id,
            message=message,
            steps=tuple(steps.get(position, ())),
            confidence=confidence,
        )
    return flags


def episode_verdicts(
    batch: EpisodeBatch,
    metrics: EpisodeMetrics,
    claims: ClaimSet,
    *,
    confidences: Mapping[str, str] | None = None,
) -> list[EpisodeResult]:
    """Flags and verdict for every episode, in episode-position order.

    An episode is FAIL if any flag is FAIL, else WARN if any flag fired, else PASS.
    An exact duplicate is not also reported as a near duplicate. Each flag carries its
    claim's confidence from ``confidences`` (claim id -> level name); definitional checks
    are ``DEFINITIONAL``.
    """
    confidences = confidences or {}
    per_episode: dict[int, list[Flag]] = defaultdict(list)
    for item in (*claims.claims, *claims.checks):
        confidence = "DEFINITIONAL" if isinstance(item, Check) else confidences.get(item.id, "")
        for position, flag in _claim_flags(item, metrics, batch, confidence).items():
            per_episode[position].append(flag)
    results = []
    for position in range(batch.n_episodes):
        flags = per_episode.get(position, [])
        kinds = {f.kind for f in flags}
        for kind, implied in _IMPLIED.items():
            if kind in kinds:  # report a fault once, not also as the fault it implies
                flags = [f for f in flags if f.kind != implied]
        verdict = max((f.severity for f in flags), key=VERDICT_RANK.__getitem__, default="PASS")
        results.append(
            EpisodeResult(
                episode_index=int(batch.episode_index[position]),
                length=int(batch.lengths[position]),
                verdict=verdict,
                flags=tuple(sorted(flags, key=lambda f: -VERDICT_RANK[f.severity])),
            )
        )
    return results
