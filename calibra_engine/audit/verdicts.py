"""Verdicts: turn per-episode metrics into flags citing claims, then PASS / WARN / FAIL."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping

import numpy as np

from calibra_engine.audit.episode_metrics import EpisodeMetrics
from calibra_engine.audit.registry import FLAG_KIND
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import Check, Claim, ClaimSet
from calibra_engine.errors import ClaimError
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.reports import VERDICT_RANK, EpisodeResult, Flag

__all__ = [
    "DUPLICATE_KINDS",
    "DUPLICATE_METRICS",
    "FLAG_KIND",
    "badness",
    "claim_flags",
    "collect_flags",
    "episode_verdict",
    "episode_verdicts",
    "fill_advice",
    "reduce_verdicts",
]


# a flag kind -> the kind it always implies (an exact copy is also a near copy, a zeroed
# block is also a frozen one)
_IMPLIED = {"exact_duplicate": "near_duplicate", "zeroed_block": "frozen_block"}

DUPLICATE_METRICS = ("is_exact_duplicate", "near_duplicate_distance")
DUPLICATE_KINDS = ("exact_duplicate", "near_duplicate")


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


def _context(
    metrics: EpisodeMetrics, batch: EpisodeBatch, position: int, duplicate_of: int
) -> dict[str, object]:
    values = metrics.values
    start_s, end_s = values["idle_start_s"][position], values["idle_end_s"][position]
    return {
        "length": int(batch.lengths[position]),
        "where": "start" if start_s >= end_s else "end",
        "idle_s": float(max(start_s, end_s)),
        "duplicate_of": duplicate_of if duplicate_of >= 0 else "?",
    }


def _thresholds(item: Claim | Check) -> tuple[float | None, float | None]:
    """(WARN, FAIL) limits of ``item``: a FAIL claim has no WARN limit, a check neither."""
    if isinstance(item, Check):
        return None, None
    if item.severity == "FAIL":
        return None, item.threshold
    return item.threshold, item.fail_threshold


def _hits(item: Claim | Check, values: np.ndarray) -> np.ndarray:
    if isinstance(item, Check):
        return values > 0
    with np.errstate(invalid="ignore"):
        return values > item.threshold if item.direction == "max" else values < item.threshold


def claim_flags(
    item: Claim | Check,
    metrics: EpisodeMetrics,
    batch: EpisodeBatch,
    confidence: str,
    duplicate_of: np.ndarray,
) -> dict[int, Flag]:
    """The flag ``item`` raises on each episode position it fires on.

    Parameters
    ----------
    item : Claim or Check
    metrics : EpisodeMetrics
    batch : EpisodeBatch
        Gives episode indices and lengths (a skeleton without steps is enough).
    confidence : str
        The claim's confidence level (``DEFINITIONAL`` for checks).
    duplicate_of : ndarray of shape (n_episodes,), int64
        Episode index of the kept member of each duplicate, -1 elsewhere.

    Returns
    -------
    dict of int to Flag
        By episode position. ``threshold`` is the limit that fired (``fail_threshold``
        when the flag escalates to FAIL), ``warn_threshold`` and ``fail_threshold`` both.
    """
    if item.metric not in metrics.values:
        if item.metric in ("contact_density", "grasp_event_rate"):
            return {}  # no gripper channel: nothing to threshold
        raise ClaimError(f"claim {item.id} thresholds unknown metric '{item.metric}'")
    values = metrics.values[item.metric]
    kind = FLAG_KIND.get(item.metric, item.metric)
    steps = _ranges_by_episode(metrics.ranges.get(kind))
    warn, fail = _thresholds(item)
    flags = {}
    for position in np.flatnonzero(_hits(item, values)).tolist():
        value = float(values[position])
        escalated = warn is not None and fail is not None and item.exceeds(value, fail)
        severity = "FAIL" if escalated else item.severity
        fired = fail if severity == "FAIL" else warn
        twin = int(duplicate_of[position])
        context = _context(metrics, batch, position, twin)
        parameters = dict(getattr(item, "parameters", {}))  # advice templates read {jump_speed}...
        message = fill_advice(
            item.advice,
            **parameters,
            value=value,
            threshold=0.0 if fired is None else fired,
            limit=0.0 if fired is None else fired,
            fail_threshold=getattr(item, "fail_threshold", None),
            **context,
        )
        flags[position] = Flag(
            kind=kind,
            episode_index=int(batch.episode_index[position]),
            severity=severity,
            value=value,
            threshold=0.0 if fired is None else fired,
            claim=item.id,
            message=message,
            steps=tuple(steps.get(position, ())),
            confidence=confidence,
            warn_threshold=warn,
            fail_threshold=fail,
            duplicate_of=twin if kind in DUPLICATE_KINDS and twin >= 0 else None,
        )
    return flags


def collect_flags(
    batch: EpisodeBatch,
    metrics: EpisodeMetrics,
    claims: ClaimSet,
    *,
    confidences: Mapping[str, str] | None = None,
    duplicate_of: np.ndarray | None = None,
    duplicates: bool | None = None,
) -> dict[int, list[Flag]]:
    """Flags of every claim and check by episode position.

    ``duplicates`` True keeps only the duplicate claims, False only the others, None all.
    ``duplicate_of`` (episode index of each duplicate's kept member) defaults to
    ``metrics.duplicate_of`` (positions).
    """
    confidences = confidences or {}
    if duplicate_of is None:
        twin = metrics.duplicate_of
        duplicate_of = np.where(twin >= 0, np.asarray(batch.episode_index)[twin], -1)
    per_episode: dict[int, list[Flag]] = defaultdict(list)
    for item in (*claims.claims, *claims.checks):
        if duplicates is not None and (item.metric in DUPLICATE_METRICS) != duplicates:
            continue
        confidence = "DEFINITIONAL" if isinstance(item, Check) else confidences.get(item.id, "")
        for position, flag in claim_flags(item, metrics, batch, confidence, duplicate_of).items():
            per_episode[position].append(flag)
    return per_episode


def badness(per_episode: Mapping[int, list[Flag]], n_episodes: int) -> np.ndarray:
    """Quality rank of each episode from its flags: worst severity first, then their count."""
    out = np.zeros(n_episodes, np.int64)
    for position, flags in per_episode.items():
        worst = max((VERDICT_RANK[f.severity] for f in flags), default=0)
        out[position] = worst * 1_000_000 + len(flags)
    return out


def reduce_verdicts(
    batch: EpisodeBatch, per_episode: Mapping[int, list[Flag]]
) -> list[EpisodeResult]:
    """Verdict of every episode from its flags, in episode-position order.

    An episode is FAIL if any flag is FAIL, else WARN if any flag fired, else PASS; a fault
    is reported once, not also as the fault it implies (an exact copy is not also a near
    copy, a zeroed block not also a frozen one).
    """
    index = np.asarray(batch.episode_index).tolist()
    lengths = np.asarray(batch.lengths).tolist()
    return [
        episode_verdict(index[position], lengths[position], per_episode.get(position))
        for position in range(batch.n_episodes)
    ]


def episode_verdict(episode_index: int, length: int, flags: list[Flag] | None) -> EpisodeResult:
    """One episode's verdict from its flags (see :func:`reduce_verdicts`)."""
    if not flags:  # most episodes: no flag to filter, rank or sort
        return EpisodeResult(episode_index, length, "PASS", ())
    kinds = {f.kind for f in flags}
    for kind, implied in _IMPLIED.items():
        if kind in kinds:
            flags = [f for f in flags if f.kind != implied]
    verdict = max((f.severity for f in flags), key=VERDICT_RANK.__getitem__, default="PASS")
    return EpisodeResult(
        episode_index=episode_index,
        length=length,
        verdict=verdict,
        flags=tuple(sorted(flags, key=lambda f: -VERDICT_RANK[f.severity])),
    )


def episode_verdicts(
    batch: EpisodeBatch,
    metrics: EpisodeMetrics,
    claims: ClaimSet,
    *,
    confidences: Mapping[str, str] | None = None,
) -> list[EpisodeResult]:
    """Flags and verdict for every episode, the duplicate values taken as ``metrics`` has them.

    Each flag carries its claim's confidence from ``confidences`` (claim id -> level name);
    definitional checks are ``DEFINITIONAL``. The audit drivers group duplicates first
    (:func:`calibra_engine.audit.scoring.score_episodes`); this is for metric values that
    arrive already measured (``calibra watch --stream``).
    """
    flags = collect_flags(batch, metrics, claims, confidences=confidences)
    return reduce_verdicts(batch, flags)
