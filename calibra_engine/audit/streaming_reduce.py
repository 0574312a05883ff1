"""Dataset-level reductions of chunk summaries: duplicates across chunks, entropy and PCA.

Each reduction repeats the in-memory computation on the per-episode summaries gathered
from every chunk: duplicates from content hashes and fingerprints
(:func:`calibra_engine.metrics.faults.duplicate_episodes`), marginal entropies from
per-episode histogram counts (:func:`calibra_engine.metrics.coverage.entropy_bootstrap`),
the first principal component's share from per-episode covariance moments
(:mod:`calibra_engine.audit.coverage_summary`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.coverage_summary import entropy_summary, first_component_summary
from calibra_engine.metrics.fingerprint import fingerprint_neighbors

__all__ = [
    "CrossChunkDuplicates",
    "cross_chunk_duplicates",
    "entropy_summary",
    "first_component_summary",
]

NEAR_THRESHOLD = 0.03  # faults.duplicate_episodes' default (RMS range-scale units)


@dataclass(frozen=True)
class CrossChunkDuplicates:
    """Duplicates among all episodes of all chunks (positions over the whole dataset).

    Attributes
    ----------
    duplicate_of : ndarray of shape (n_episodes,), int64
        Earlier twin's position, or -1.
    is_exact_duplicate : ndarray of shape (n_episodes,), bool
    nearest_distance : ndarray of shape (n_episodes,)
        RMS fingerprint distance to the nearest other episode (NaN when none).
    """

    duplicate_of: NDArray[np.int64]
    is_exact_duplicate: NDArray[np.bool_]
    nearest_distance: NDArray[np.float64]


def _hash_twins(hashes: NDArray[np.uint64], lengths: NDArray[np.int64]) -> NDArray[np.int64]:
    """Earliest episode with the same content hash and length, or -1 (no element check)."""
    positions = np.arange(hashes.size)
    order = np.lexsort((positions, lengths, hashes))
    key_changes = np.ones(order.size, dtype=bool)
    key_changes[1:] = (np.diff(hashes[order]) != 0) | (np.diff(lengths[order]) != 0)
    first = order[np.flatnonzero(key_changes)[np.cumsum(key_changes) - 1]]
    twin = np.full(hashes.size, -1, dtype=np.int64)
    twin[order] = np.where(first != order, first, -1)
    return twin


def cross_chunk_duplicates(
    hashes: NDArray[np.uint64],
    lengths: NDArray[np.int64],
    fingerprints: NDArray[np.floating],
    *,
    n_fingerprint_features: int,
    near_threshold: float = NEAR_THRESHOLD,
) -> CrossChunkDuplicates:
    """Exact and near duplicates over every episode, as ``faults.duplicate_episodes``.

    Exact twins share a 64-bit content hash and a length. Unlike the in-memory path,
    the elements are not compared again (the twins may sit in different chunks): two
    distinct episodes collide with probability about n_episodes² / 2⁶⁵ (1e-9 at 200k).

    Parameters
    ----------
    hashes : ndarray of shape (n_episodes,), uint64
    lengths : ndarray of shape (n_episodes,), int64
    fingerprints : ndarray of shape (n_episodes, k)
        On one origin for all chunks; possibly PCA-reduced (then distances are those of
        the projection, never longer than the full ones).
    n_fingerprint_features : int
        Width of the full fingerprint (distances are divided by its square root).
    near_threshold : float, default=0.03

    Returns
    -------
    CrossChunkDuplicates
    """
    n_episodes = hashes.size
    exact_twin = _hash_twins(hashes, lengths)
    scale = np.sqrt(n_fingerprint_features)
    neighbors = fingerprint_neighbors(fingerprints, radius=near_threshold * scale)
    position = neighbors.within_position
    close = (position >= 0) & (position < np.arange(n_episodes)[:, None])
    has_near = close.any(axis=1)
    near_twin = np.where(has_near, position[np.arange(n_episodes), close.argmax(axis=1)], -1)
    is_exact = exact_twin >= 0
    return CrossChunkDuplicates(
        duplicate_of=np.where(is_exact, exact_twin, near_twin).astype(np.int64),
        is_exact_duplicate=is_exact,
        nearest_distance=neighbors.nearest_distance / scale,
    )
