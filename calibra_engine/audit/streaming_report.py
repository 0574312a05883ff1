"""The report of a streamed audit: chunk summaries gathered into one per-episode table.

Per-episode values are concatenated in episode order, the duplicates are linked over all
episodes, then flags, groups and verdicts come from the same core as in memory
(:func:`calibra_engine.audit.scoring.score_episodes`), and the dataset metrics follow.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from calibra_engine import __version__
from calibra_engine.audit.chunk_scoring import ChunkContext, ChunkSummary, EpisodeSource
from calibra_engine.audit.coverage_summary import entropy_summary, first_component_summary
from calibra_engine.audit.dataset_metrics import summarize_episode_values
from calibra_engine.audit.dataset_warnings import (
    angle_warnings,
    clock_warnings,
    control_warnings,
    hold_warnings,
    reference_warnings,
)
from calibra_engine.audit.duplicates import (
    DuplicateLinks,
    duplicate_links,
    group_duplicates,
    hash_twins,
    near_radius,
    novelty,
)
from calibra_engine.audit.episode_metrics import EpisodeMetrics
from calibra_engine.audit.run import dataset_facts
from calibra_engine.audit.scoring import score_episodes
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.claims.evidence import claim_confidences
from calibra_engine.formats.declared_schema import source_schema_warnings
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.reports import DiagnosticReport, EpisodeResult

__all__ = ["gathered_report"]


class _Table:
    """Per-episode arrays of the whole dataset, filled chunk by chunk (chunks then freed)."""

    def __init__(self, lengths: NDArray[np.int64], first: ChunkSummary) -> None:
        n_episodes = lengths.size
        self.lengths = lengths
        self.episode_index = np.zeros(n_episodes, np.int64)
        self.values = {k: np.zeros(n_episodes) for k in first.values}
        self.dead_dims = np.zeros((n_episodes, first.dead_dims.shape[1]), bool)
        self.hashes = np.zeros(n_episodes, np.uint64)
        self.fingerprints = np.zeros((n_episodes, first.fingerprints.shape[1]), np.float32)
        self.action_counts = self._counts(n_episodes, first.action_counts)
        self.state_counts = None
        if first.state_counts is not None:
            self.state_counts = self._counts(n_episodes, first.state_counts)
        self.moments = np.zeros((n_episodes, first.moments.shape[1]))
        self.ranges: dict[str, list[StepRanges]] = {}
        self.warnings: dict[str, None] = {}
        self.timestamps_synthesized = True
        self.n_filled = 0

    @staticmethod
    def _counts(n_episodes: int, counts: NDArray) -> NDArray[np.float32]:
        # float32 is exact for counts below 2**24 and is what the bootstrap multiplies
        return np.zeros((n_episodes, counts.shape[1] * counts.shape[2]), np.float32)

    def add(self, summary: ChunkSummary) -> None:
        rows = slice(summary.start, summary.start + summary.lengths.size)
        if not np.array_equal(summary.lengths, self.lengths[rows]):
            raise ValueError(f"chunk at episode position {summary.start} has unplanned lengths")
        self.episode_index[rows] = summary.episode_index
        for name, values in summary.values.items():
            self.values[name][rows] = values
        self.dead_dims[rows] = summary.dead_dims
        self.hashes[rows] = summary.content_hash
        self.fingerprints[rows] = summary.fingerprints
        self.action_counts[rows] = summary.action_counts.reshape(summary.lengths.size, -1)
        if self.state_counts is not None and summary.state_counts is not None:
            self.state_counts[rows] = summary.state_counts.reshape(summary.lengths.size, -1)
        self.moments[rows] = summary.moments
        for kind, ranges in summary.ranges.items():
            shifted = StepRanges(
                ranges.episode_position + summary.start, ranges.start_step, ranges.stop_step
            )
            self.ranges.setdefault(kind, []).append(shifted)
        self.warnings.update(dict.fromkeys(summary.warnings))
        self.timestamps_synthesized &= summary.timestamps_synthesized
        self.n_filled += summary.lengths.size

    def step_ranges(self) -> dict[str, StepRanges]:
        return {
            kind: StepRanges(
                np.concatenate([r.episode_position for r in parts]),
                np.concatenate([r.start_step for r in parts]),
                np.concatenate([r.stop_step for r in parts]),
            )
            for kind, parts in self.ranges.items()
        }


def _duplicate_links(table: _Table, context: ChunkContext) -> DuplicateLinks:
    """Links over all episodes from the gathered hashes and fingerprints."""
    return duplicate_links(
        hash_twins(table.hashes, table.lengths),
        table.fingerprints,
        radius=near_radius(context.claims),
        n_features=context.n_fingerprint_features,
    )


def _facts(
    sample: EpisodeBatch,
    table: _Table,
    source: EpisodeSource,
    context: ChunkContext,
    streaming: Mapping[str, object],
    episodes: Sequence[EpisodeResult],
) -> dict:
    facts = dataset_facts(sample)
    facts.update(
        episodes=int(table.lengths.size),
        steps=int(table.lengths.sum()),
        timestamps_synthesized=bool(table.timestamps_synthesized),
        warnings=[
            *source.warnings,
            *table.warnings,
            *source.final_warnings(table.episode_index, table.lengths),
            *source_schema_warnings(source, sample),
            *reference_warnings(
                context.reference, tuple(sample.action_names), int(table.lengths.size)
            ),
            *control_warnings(sample.source.control, episodes),
            *hold_warnings(sample, context.reference.scales),  # the sample's
            *angle_warnings(sample),  # the sample's
            *clock_warnings(sample, context.reference.scales),  # the sample's
        ],
        streaming=dict(streaming),
    )
    return facts


def gathered_report(
    summaries: Iterable[ChunkSummary],
    source: EpisodeSource,
    sample: EpisodeBatch,
    context: ChunkContext,
    streaming: Mapping[str, object],
    *,
    n_resamples: int,
    rng: int,
) -> DiagnosticReport:
    """One :class:`DiagnosticReport` from the chunk summaries of every episode.

    Parameters
    ----------
    summaries : iterable of ChunkSummary
        Covering every episode of ``source`` once, in any order; each is copied into the
        per-episode table and dropped, so a generator keeps one chunk alive at a time.
    source : EpisodeSource
        For the episode lengths, load warnings and metadata cross-checks.
    sample : EpisodeBatch
        The reference sample (gives the format, rate and column names).
    context : ChunkContext
    streaming : mapping
        How the run was chunked (``dataset["streaming"]``).
    n_resamples, rng
        Bootstrap settings.

    Returns
    -------
    DiagnosticReport
    """
    lengths = np.asarray(source.episode_lengths, dtype=np.int64)
    table: _Table | None = None
    for summary in summaries:
        table = _Table(lengths, summary) if table is None else table
        table.add(summary)
    if table is None or table.n_filled != lengths.size:
        raise ValueError("chunk summaries do not cover every episode once")
    links = _duplicate_links(table, context)
    table.fingerprints = np.zeros((0, 0), np.float32)  # free before the bootstrap
    table.values["novelty"] = novelty(links.nearest_distance)
    metrics = EpisodeMetrics(
        table.values, table.step_ranges(), np.full(lengths.size, -1, np.int64), table.dead_dims
    )
    n_steps = int(lengths.sum())
    skeleton = EpisodeBatch(  # episode indices and lengths only: (n_steps, 0) holds no data
        action=np.zeros((n_steps, 0), np.float32),
        state=None,
        timestamp_s=np.zeros(n_steps),  # calloc'ed zero pages: untouched, not resident
        offsets=offsets_from_lengths(lengths),
        episode_index=table.episode_index,
    )
    claims = context.claims
    scored = score_episodes(
        skeleton,
        metrics,
        claims,
        assign=lambda rank: group_duplicates(links, rank, table.episode_index),
        confidences=claim_confidences(claims),
    )
    values = scored.values
    metric_summaries = summarize_episode_values(values, n_resamples=n_resamples, rng=rng)
    n_dims = table.dead_dims.shape[1]
    metric_summaries["action_entropy_bits"] = entropy_summary(
        table.action_counts.reshape(lengths.size, n_dims, -1),
        "action",
        n_resamples=n_resamples,
        rng=rng,
    )
    if table.state_counts is not None:
        metric_summaries["state_entropy_bits"] = entropy_summary(
            table.state_counts.reshape(lengths.size, sample.state.shape[1], -1),
            "state",
            n_resamples=n_resamples,
            rng=rng,
        )
    metric_summaries["pca_explained_variance_1"] = first_component_summary(
        table.moments, n_resamples=n_resamples, rng=rng
    )
    return DiagnosticReport(
        dataset=_facts(sample, table, source, context, streaming, scored.episodes),
        metrics=metric_summaries,
        episodes=scored.episodes,
        per_episode=values,
        seed=rng,
        claims_used=[c.id for c in claims.claims] + [c.id for c in claims.checks],
        calibra_version=__version__,
        duplicate_groups=scored.groups,
    )
