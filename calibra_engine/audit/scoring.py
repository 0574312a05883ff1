"""The audit core shared by every driver: flags, duplicate groups, duplicate flags, verdicts.

The in-memory audit (:func:`calibra_engine.audit.run.audit_batch`), the streamed / Ray
audit (:func:`calibra_engine.audit.streaming_report.gathered_report`) and ``calibra watch``
(:class:`calibra_engine.watch.scorer.IncrementalScorer`) each measure the per-episode metric
table (:func:`calibra_engine.audit.episode_metrics.compute_episode_metrics`) against one
:class:`~calibra_engine.audit.reference.AuditReference`, find the duplicate links
(:mod:`calibra_engine.audit.duplicates`) and then call :func:`score_episodes`, which

1. raises every non-duplicate flag (:func:`~calibra_engine.audit.verdicts.collect_flags`)
   and reduces them to PASS / WARN / FAIL (:func:`score_before_duplicates`, which a driver
   may call earlier: nothing in it waits for the duplicate search),
2. lets the driver assign duplicates to groups, keeping each group's least-flagged member,
3. writes the duplicate values and raises the duplicate flags, naming the kept member,
4. reduces again the flags of the episodes that got a duplicate flag.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.duplicates import DuplicateAssignment
from calibra_engine.audit.episode_metrics import EpisodeMetrics
from calibra_engine.audit.verdicts import (
    badness,
    collect_flags,
    episode_verdict,
    reduce_verdicts,
)
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet
from calibra_engine.reports.report import DuplicateGroup, EpisodeResult, Flag

__all__ = ["FirstFlags", "ScoredEpisodes", "score_before_duplicates", "score_episodes"]


@dataclass(frozen=True)
class ScoredEpisodes:
    """Verdicts and the completed per-episode table of one scoring pass.

    Attributes
    ----------
    episodes : list of EpisodeResult
        In episode-position order.
    values : dict of str to ndarray of shape (n_episodes,)
        The metric values with the duplicate values filled in, plus ``is_duplicate``,
        ``has_non_finite`` and ``is_flagged`` (0/1, the dataset rates' sources).
    groups : tuple of DuplicateGroup
    """

    episodes: list[EpisodeResult]
    values: dict[str, NDArray[np.float64]]
    groups: tuple[DuplicateGroup, ...]


@dataclass(frozen=True)
class FirstFlags:
    """Every episode's non-duplicate flags, its quality rank and its verdict from them.

    Attributes
    ----------
    flags : dict of int to list of Flag
        By episode position; positions without a flag are absent.
    badness : ndarray of shape (n_episodes,), int64
        :func:`~calibra_engine.audit.verdicts.badness` of ``flags`` (lower is better).
    episodes : list of EpisodeResult
        In episode-position order.
    """

    flags: dict[int, list[Flag]]
    badness: NDArray[np.int64]
    episodes: list[EpisodeResult]


def score_before_duplicates(
    batch: EpisodeBatch,
    metrics: EpisodeMetrics,
    claims: ClaimSet,
    *,
    confidences: Mapping[str, str] | None = None,
) -> FirstFlags:
    """Step 1 of :func:`score_episodes`: it needs no duplicate value, so a driver may run it
    while the duplicate search is still going."""
    flags = collect_flags(batch, metrics, claims, confidences=confidences, duplicates=False)
    return FirstFlags(flags, badness(flags, batch.n_episodes), reduce_verdicts(batch, flags))


def score_episodes(
    batch: EpisodeBatch,
    metrics: EpisodeMetrics,
    claims: ClaimSet,
    *,
    assign: Callable[[NDArray[np.int64]], DuplicateAssignment],
    confidences: Mapping[str, str] | None = None,
    first: FirstFlags | None = None,
) -> ScoredEpisodes:
    """Flags, duplicate groups and verdicts of every episode of ``batch``.

    Parameters
    ----------
    batch : EpisodeBatch
        Episode indices and lengths (a skeleton without steps is enough).
    metrics : EpisodeMetrics
        The per-episode table; its duplicate values are overwritten.
    claims : ClaimSet
    assign : callable
        ``assign(badness)`` -> :class:`DuplicateAssignment`, given each episode's quality
        rank from its other flags (lower is better); in memory and streamed this is
        :func:`~calibra_engine.audit.duplicates.group_duplicates` over all links, in watch
        the group of the nearest earlier episode.
    confidences : mapping of str to str or None, default=None
        Claim id -> confidence level.
    first : FirstFlags or None, default=None
        :func:`score_before_duplicates` of the same arguments when the driver ran it
        already; computed here when None.

    Returns
    -------
    ScoredEpisodes
    """
    if first is None:
        first = score_before_duplicates(batch, metrics, claims, confidences=confidences)
    assignment = assign(first.badness)
    values = metrics.values
    values["is_exact_duplicate"] = assignment.is_exact.astype(np.float64)
    near = (assignment.kept_index >= 0) & ~assignment.is_exact
    values["near_duplicate_distance"] = np.where(near, assignment.link_distance, np.inf)
    duplicate_flags = collect_flags(
        batch,
        metrics,
        claims,
        confidences=confidences,
        duplicate_of=assignment.kept_index,
        duplicates=True,
    )
    episodes = list(first.episodes)
    for position, flags in duplicate_flags.items():  # only the duplicates' verdicts can change
        episode = episodes[position]
        merged = [*first.flags.get(position, ()), *flags]
        episodes[position] = episode_verdict(episode.episode_index, episode.length, merged)
    verdicts = np.array([e.verdict for e in episodes])
    values["is_duplicate"] = (assignment.kept_index >= 0).astype(np.float64)
    values["has_non_finite"] = (values["n_non_finite_steps"] > 0).astype(np.float64)
    values["is_flagged"] = (verdicts != "PASS").astype(np.float64)
    return ScoredEpisodes(episodes, values, assignment.groups)
