"""Dataset-level reductions of chunk summaries: duplicates across chunks, entropy and PCA.

Each reduction repeats the in-memory computation on the per-episode summaries gathered
from every chunk: duplicates from content hashes and fingerprints
(:func:`calibra_engine.metrics.faults.duplicate_episodes`), marginal entropies from
per-episode histogram counts (:func:`calibra_engine.metrics.coverage.entropy_bootstrap`),
the first principal component's share from per-episode covariance moments
(:mod:`calibra_engine.coverage_summary`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics.coverage import entropy_bits_from_counts
from calibra_engine.metrics.fingerprint import fingerprint_neighbors
from calibra_engine.report import MetricSummary
from calibra_engine.stats import bootstrap_statistic_ci

__all__ = [
    "CrossChunkDuplicates",
    "cross_chunk_duplicates",
    "entropy_summary",
    "first_component_summary",
]

NEAR_THRESHOLD = 0.03  # faults.duplicate_episodes' default (RMS range-scale units)
_MAX_MOMENT_ENTRIES = 15_000_000  # as coverage_summary: skip the PCA CI past ~120 MB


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


def _row_mean(per_dim: NDArray[np.float64]) -> NDArray[np.float64]:
    finite = np.isfinite(per_dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(finite, per_dim, 0.0).sum(axis=-1) / finite.sum(axis=-1)


def entropy_summary(
    counts: NDArray[np.number], column: str, *, n_resamples: int, rng: int
) -> MetricSummary:
    """``<column>_entropy_bits`` from per-episode histogram counts (n_episodes, d, n_bins).

    The estimate pools every episode's counts; the interval is the bootstrap spread
    centred on it, exactly as :mod:`calibra_engine.coverage_summary` reports it.
    """
    n_episodes, n_dims, n_bins = counts.shape
    flat = counts.reshape(n_episodes, n_dims * n_bins).astype(np.float32, copy=False)

    def statistic(pooled: NDArray) -> NDArray[np.float64]:
        return _row_mean(entropy_bits_from_counts(pooled.reshape(-1, n_dims, n_bins)))

    ci = bootstrap_statistic_ci(flat, statistic, n_resamples=n_resamples, rng=rng)
    estimate = float(ci.estimate)
    half_width = 0.5 * (float(ci.high) - float(ci.low))
    return MetricSummary(
        f"{column}_entropy_bits",
        estimate,
        (max(estimate - half_width, 0.0), estimate + half_width),
        "bits",
        "coverage",
        f"mean per-dimension entropy of the {column} marginals (32-bin histograms)",
    )


def _first_component_share(pooled: NDArray, n_dims: int) -> NDArray[np.float64]:
    n = pooled[:, :1]
    mean = pooled[:, 1 : 1 + n_dims] / np.maximum(n, 1)
    second = pooled[:, 1 + n_dims :].reshape(-1, n_dims, n_dims) / np.maximum(n, 1)[:, :, None]
    covariance = second - mean[:, :, None] * mean[:, None, :]
    eigen = np.linalg.eigvalsh(covariance)
    total = eigen.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, eigen[:, -1] / total, np.nan)


def first_component_summary(
    moments: NDArray[np.float64], *, n_resamples: int, rng: int
) -> MetricSummary:
    """``pca_explained_variance_1`` from per-episode moments (n_episodes, 1 + d + d²).

    The estimate is the exact share over every finite step (the in-memory value up to
    rounding); the interval resamples episodes' moments, and is NaN past ~120 MB.
    """
    n_dims = round((-1 + float(np.sqrt(1 + 4 * (moments.shape[1] - 1)))) / 2)
    total = moments.sum(axis=0, dtype=np.float64)[None, :]
    estimate = float(_first_component_share(total, n_dims)[0]) if total[0, 0] >= 2 else np.nan
    low = high = np.nan
    if moments.size <= _MAX_MOMENT_ENTRIES and total[0, 0] >= 2:
        ci = bootstrap_statistic_ci(
            moments,
            lambda pooled: _first_component_share(pooled, n_dims),
            n_resamples=n_resamples,
            rng=rng,
        )
        low, high = float(ci.low), float(ci.high)
    return MetricSummary(
        "pca_explained_variance_1",
        estimate,
        (low, high),
        "ratio",
        "coverage",
        "variance share of the first principal component of range-normalized actions",
    )
