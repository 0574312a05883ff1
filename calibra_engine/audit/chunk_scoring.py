"""One chunk of whole episodes scored against a fixed reference, kept as a compact summary.

The streaming audit (:mod:`calibra_engine.audit.streaming`) and its Ray backend
(:mod:`calibra_engine.audit.distributed`) both call :func:`score_chunk`; a chunk's summary holds
only per-episode values and what the dataset-level reductions need later (content hashes,
fingerprints, histogram counts, covariance moments), never its steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.duplicates import N_FINGERPRINT_POINTS
from calibra_engine.audit.episode_metrics import compute_episode_metrics
from calibra_engine.audit.reference import AuditReference, measure_reference
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet
from calibra_engine.metrics import coverage
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.metrics.fingerprint import dataset_median, trajectory_fingerprint
from calibra_engine.metrics.twins import content_hash

__all__ = [
    "N_BINS",
    "N_FINGERPRINT_POINTS",
    "ChunkContext",
    "ChunkSummary",
    "EpisodeSource",
    "measure_context",
    "score_chunk",
]

N_BINS = 32  # entropy histogram bins, as coverage.action_entropy_bits


class EpisodeSource(Protocol):
    """What the streaming audit reads from: episode lengths and chunks of whole episodes."""

    warnings: tuple[str, ...]

    @property
    def episode_lengths(self) -> NDArray[np.int64]:
        """Steps per episode, shape (n_episodes,)."""

    @property
    def episode_task_index(self) -> NDArray[np.int64] | None:
        """Task of each episode, shape (n_episodes,), or None when the source has none."""

    def read_range(self, start: int, stop: int) -> EpisodeBatch:
        """Episodes at positions ``start..stop-1``."""

    def read_positions(self, positions: NDArray[np.int64]) -> EpisodeBatch:
        """Episodes at the increasing ``positions``."""

    def final_warnings(self, episode_index: NDArray, lengths: NDArray) -> list[str]:
        """Metadata cross-checks once every episode's index and length is known."""


@dataclass(frozen=True)
class ChunkContext:
    """Everything measured once on the reference sample and shipped to every chunk.

    Attributes
    ----------
    reference : AuditReference
        Scales and fences of the sample (``measure_reference``).
    claims : ClaimSet
    fingerprint_center : ndarray of shape (n_points * d,)
        Sample median over range scale, tiled: fingerprints of all chunks share one origin.
    fingerprint_basis : ndarray of shape (n_points * d, k) or None
        Orthonormal PCA directions of the sample's fingerprints when the full fingerprints
        would not fit the memory budget; None keeps them whole.
    action_bins, state_bins : tuple of ndarray of shape (d,), or None
        Histogram range (0.5th, 99.5th percentile of the sample) per dimension.
    moment_center : ndarray of shape (d,)
        Mean of the sample's range-normalized actions (conditions the covariance sums).
    """

    reference: AuditReference
    claims: ClaimSet
    fingerprint_center: NDArray[np.float64]
    fingerprint_basis: NDArray[np.float64] | None
    action_bins: tuple[NDArray[np.float64], NDArray[np.float64]]
    state_bins: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    moment_center: NDArray[np.float64]

    @property
    def n_fingerprint_features(self) -> int:
        """Width of a full (unreduced) fingerprint."""
        return int(self.fingerprint_center.size)


def _absolute_fingerprints(batch: EpisodeBatch, reference: AuditReference) -> NDArray[np.float64]:
    """Fingerprints on one origin (0) for every chunk, so chunks compare with each other."""
    n_dims = batch.action.shape[1]
    return trajectory_fingerprint(
        batch, n_points=N_FINGERPRINT_POINTS, scales=reference.scales, center=np.zeros(n_dims)
    )


def _fingerprint_basis(fingerprints: NDArray[np.float64], n_components: int) -> NDArray:
    rows = fingerprints[np.isfinite(fingerprints).all(axis=1)]
    rows = rows - rows.mean(axis=0) if rows.shape[0] else np.eye(fingerprints.shape[1])
    _, _, vt = np.linalg.svd(rows, full_matrices=False)
    basis = np.zeros((fingerprints.shape[1], n_components))
    basis[:, : min(n_components, vt.shape[0])] = vt[:n_components].T
    return basis


def measure_context(
    sample: EpisodeBatch, claims: ClaimSet, *, n_fingerprint_components: int | None = None
) -> ChunkContext:
    """Measure the :class:`ChunkContext` on the reference ``sample``.

    Parameters
    ----------
    sample : EpisodeBatch
        Evenly spaced episodes of the dataset (all of them when it is small).
    claims : ClaimSet
    n_fingerprint_components : int or None, default=None
        Keep fingerprints PCA-reduced to this many components; None keeps them whole.

    Returns
    -------
    ChunkContext
    """
    reference = measure_reference(sample)
    absolute = _absolute_fingerprints(sample, reference)
    center = np.tile(
        dataset_median(sample.action) / reference.scales.action_range, N_FINGERPRINT_POINTS
    )
    basis = None
    if n_fingerprint_components is not None and n_fingerprint_components < absolute.shape[1]:
        basis = _fingerprint_basis(absolute - center, n_fingerprint_components)
    action = coverage.marginal_histograms(sample, n_bins=N_BINS)
    state = None
    if sample.state is not None:
        histograms = coverage.marginal_histograms(sample, n_bins=N_BINS, column="state")
        state = (histograms.low, histograms.high)
    normalized = sample.action.astype(np.float64) / reference.scales.action_range
    finite = normalized[np.isfinite(normalized).all(axis=1)]
    moment_center = finite.mean(axis=0) if finite.shape[0] else np.zeros(normalized.shape[1])
    return ChunkContext(
        reference, claims, center, basis, (action.low, action.high), state, moment_center
    )


@dataclass(frozen=True)
class ChunkSummary:
    """Per-episode results of one chunk (arrays have ``n_episodes`` rows, chunk order).

    Attributes
    ----------
    start : int
        Episode position (in the whole dataset) of the chunk's first episode.
    episode_index, lengths : ndarray of shape (n_episodes,), int64
    values : dict of str to ndarray of shape (n_episodes,)
        ``compute_episode_metrics`` values; the duplicate-dependent ones
        (``is_exact_duplicate``, ``near_duplicate_distance``, ``novelty``) are recomputed
        across chunks later.
    ranges : dict of str to StepRanges
        Flagged step ranges; ``episode_position`` counts within the chunk.
    dead_dims : ndarray of shape (n_episodes, d), bool
    content_hash : ndarray of shape (n_episodes,), uint64
    fingerprints : ndarray of shape (n_episodes, k), float32
        On the context's origin; PCA-reduced when the context has a basis.
    action_counts : ndarray of shape (n_episodes, d, N_BINS), int32
    state_counts : ndarray of shape (n_episodes, d_state, N_BINS), int32, or None
    moments : ndarray of shape (n_episodes, 1 + d + d * d), float64
        Finite-step count, Σx and Σxxᵀ of range-normalized, centred actions.
    timestamps_synthesized : bool
    warnings : tuple of str
    """

    start: int
    episode_index: NDArray[np.int64]
    lengths: NDArray[np.int64]
    values: dict[str, NDArray[np.float64]]
    ranges: dict[str, StepRanges]
    dead_dims: NDArray[np.bool_]
    content_hash: NDArray[np.uint64]
    fingerprints: NDArray[np.float32]
    action_counts: NDArray[np.int32]
    state_counts: NDArray[np.int32] | None
    moments: NDArray[np.float64]
    timestamps_synthesized: bool
    warnings: tuple[str, ...]


def _moments(batch: EpisodeBatch, context: ChunkContext) -> NDArray[np.float64]:
    """Per-episode [count, Σx, Σxxᵀ] of finite, range-normalized, centred actions."""
    values = batch.action.astype(np.float64) / context.reference.scales.action_range
    values -= context.moment_center
    finite = np.isfinite(values).all(axis=1)
    values[~finite] = 0.0
    starts = batch.offsets[:-1]
    n_dims = values.shape[1]
    table = np.empty((batch.n_episodes, 1 + n_dims + n_dims * n_dims))
    table[:, 0] = np.add.reduceat(finite.astype(np.float64), starts)
    table[:, 1 : 1 + n_dims] = np.add.reduceat(values, starts, axis=0)
    second = table[:, 1 + n_dims :].reshape(batch.n_episodes, n_dims, n_dims)
    for j in range(n_dims):  # loop over dimension pairs only (d is small)
        for k in range(j, n_dims):
            second[:, j, k] = np.add.reduceat(values[:, j] * values[:, k], starts)
            second[:, k, j] = second[:, j, k]
    return table


def score_chunk(
    source: EpisodeSource, start: int, stop: int, context: ChunkContext
) -> ChunkSummary:
    """Read episodes ``start..stop-1`` of ``source`` and summarize them against ``context``.

    Per-episode values equal those of ``compute_episode_metrics`` on the whole dataset
    with the same reference, except the duplicate-dependent ones, which need every
    episode: they are placeholders here, computed from ``content_hash`` and
    ``fingerprints`` once every chunk is in.

    Returns
    -------
    ChunkSummary
    """
    batch = source.read_range(start, stop)
    reference = context.reference
    metrics = compute_episode_metrics(batch, reference=reference, claims=context.claims)
    fingerprints = _absolute_fingerprints(batch, reference)
    fingerprints -= context.fingerprint_center
    if context.fingerprint_basis is not None:
        fingerprints = fingerprints @ context.fingerprint_basis
    state_counts = None
    if batch.state is not None and context.state_bins is not None:
        state_counts = coverage.histogram_counts(
            batch.state, batch.offsets, *context.state_bins, n_bins=N_BINS
        )
    return ChunkSummary(
        start=start,
        episode_index=np.asarray(batch.episode_index),
        lengths=batch.lengths,
        values=dict(metrics.values),
        ranges=dict(metrics.ranges),
        dead_dims=np.asarray(metrics.dead_dims),
        content_hash=content_hash(batch),
        fingerprints=fingerprints.astype(np.float32),
        action_counts=coverage.histogram_counts(
            batch.action, batch.offsets, *context.action_bins, n_bins=N_BINS
        ),
        state_counts=state_counts,
        moments=_moments(batch, context),
        timestamps_synthesized=bool(batch.timestamps_synthesized),
        warnings=tuple(batch.warnings),
    )
