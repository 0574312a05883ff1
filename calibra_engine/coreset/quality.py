"""Stage 1 of coreset selection: the quality filter and a per-episode quality score.

The filter reads the audit's verdicts, whose thresholds live in ``claims/`` and are
length-unbiased (pooled dataset scales; tested in ``tests/real/test_detection_quality.py``):

* every **FAIL** episode is rejected;
* a **WARN** episode is rejected when one of its flags is a fault that poisons training
  (``POISON_KINDS``: duplicates over-weight one demonstration; frozen or zeroed blocks,
  NaN/inf, dead dimensions and jerk spikes teach the policy to reproduce sensor or
  teleoperation glitches; truncated episodes teach it to stop early, and a
  ``short_episode`` (length below Q1 − 1.5·IQR) is treated as one, because where end
  states vary the truncation check cannot confirm it (G1: every injected truncation is
  flagged short, few are flagged truncated); dropped frames, jitter and backwards clocks
  misalign action chunks with time);
* a WARN episode whose flags are all benign (``idle``: trim it instead;
  ``velocity_discontinuity``: a fast but real correction) is kept.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.stats import rankdata

from calibra_engine.audit.registry import BENIGN_KINDS, POISON_KINDS
from calibra_engine.reports import DiagnosticReport, EpisodeResult

__all__ = [
    "BENIGN_KINDS",
    "POISON_KINDS",
    "QUALITY_METRICS",
    "filter_reason",
    "quality_filter",
    "quality_scores",
]


# metric -> +1 when larger is worse, -1 when larger is better (LDLJ: closer to 0 is smoother)
QUALITY_METRICS = {
    "jerk_spike_rate": 1,
    "velocity_discontinuity_rate": 1,
    "dropout_rate": 1,
    "jitter_cv": 1,
    "frozen_rate": 1,
    "zeroed_rate": 1,
    "idle_rate": 1,
    "ldlj": -1,
}


def filter_reason(episode: EpisodeResult, *, poison_kinds: frozenset[str] = POISON_KINDS) -> str:
    """Why stage 1 rejects ``episode``, or ``""`` when it passes.

    The reason lists the rejecting flags as ``"FAIL: frozen_block (faults.frozen_rate)"``,
    joined by ``"; "`` (FAIL flags first, as the audit sorts them).
    """
    if episode.verdict == "PASS":
        return ""
    if episode.verdict == "FAIL":
        rejecting = [f for f in episode.flags if f.severity == "FAIL"]
    else:
        rejecting = [f for f in episode.flags if f.kind in poison_kinds]
    return "; ".join(f"{f.severity}: {f.kind} ({f.claim})" for f in rejecting)


def quality_filter(
    report: DiagnosticReport, *, poison_kinds: frozenset[str] = POISON_KINDS
) -> dict[int, str]:
    """Episodes rejected by stage 1, as ``{episode_position: reason}``.

    Parameters
    ----------
    report : DiagnosticReport
        Audit of the dataset (``report.episodes`` in episode-position order).
    poison_kinds : frozenset of str, default=POISON_KINDS
        WARN flag kinds that reject an episode.

    Returns
    -------
    dict of int to str
        Position -> reason (see :func:`filter_reason`); positions in ascending order.
    """
    rejected = {}
    for position, episode in enumerate(report.episodes):
        reason = filter_reason(episode, poison_kinds=poison_kinds)
        if reason:
            rejected[position] = reason
    return rejected


def quality_scores(report: DiagnosticReport) -> NDArray[np.float64]:
    """Per-episode quality in [0, 1] (1 best): mean percentile rank over ``QUALITY_METRICS``.

    Each metric is ranked across episodes (ties share their mean rank; scipy
    ``rankdata``), mapped to a badness in [0, 1] with 1 the worst episode, and the score
    is 1 minus the mean badness. Ranks make the score scale-free and insensitive to a few
    extreme values; a NaN metric value (e.g. LDLJ of a too-short episode) counts as the
    median (badness 0.5). Metrics absent from the report are skipped; with none, every
    score is 0.5.

    Parameters
    ----------
    report : DiagnosticReport

    Returns
    -------
    ndarray of shape (n_episodes,)
    """
    n = len(report.episodes)
    badness = []
    for name, sign in QUALITY_METRICS.items():
        values = report.per_episode.get(name)
        if values is None or n < 2:
            continue
        values = np.asarray(values, dtype=np.float64) * sign
        finite = np.isfinite(values)
        rank = np.full(n, 0.5)
        if finite.sum() >= 2:
            ranks = rankdata(values[finite])  # 1..m, average for ties
            rank[finite] = (ranks - 1.0) / (finite.sum() - 1.0)
        badness.append(rank)
    if not badness:
        return np.full(n, 0.5)
    return 1.0 - np.mean(badness, axis=0)
