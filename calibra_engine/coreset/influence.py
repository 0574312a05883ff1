"""Influence-weighted farthest-point order: diversity biased toward novel, contact-rich, varied episodes."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.stats import rankdata

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics.coverage import entropy_bits_from_counts, marginal_histograms
from calibra_engine.reports import DiagnosticReport

__all__ = ["influence_weights", "weighted_farthest_point_order"]

WEIGHT_RANGE = (0.5, 1.5)  # the most influential episode counts 3× the least


def _unit_rank(values: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Percentile rank in [0, 1] (ties averaged); NaN -> 0.5; None without two finite values."""
    finite = np.isfinite(values)
    if finite.sum() < 2:
        return None
    rank = np.full(values.size, 0.5)
    rank[finite] = (rankdata(values[finite]) - 1.0) / (finite.sum() - 1.0)
    return rank


def influence_weights(batch: EpisodeBatch, report: DiagnosticReport) -> NDArray[np.float64]:
    """Per-episode weight in ``WEIGHT_RANGE`` from novelty, contact density and action entropy.

    Each available signal (``novelty`` and ``contact_density`` from the audit, the mean
    per-dimension action entropy in bits on shared 16-bin histograms) becomes a percentile
    rank; the weight is ``0.5 + mean rank``. Without any signal every weight is 1.

    Returns
    -------
    ndarray of shape (n_episodes,)
    """
    counts = marginal_histograms(batch, n_bins=16).counts
    per_dim_bits = entropy_bits_from_counts(counts)  # (n_episodes, d); NaN for empty
    entropy = np.where(np.isfinite(per_dim_bits), per_dim_bits, 0.0).mean(axis=1)
    signals = [report.per_episode.get("novelty"), report.per_episode.get("contact_density")]
    ranks = [_unit_rank(np.asarray(s, dtype=np.float64)) for s in signals if s is not None]
    ranks.append(_unit_rank(entropy))
    ranks = [r for r in ranks if r is not None]
    if not ranks:
        return np.ones(batch.n_episodes)
    low, high = WEIGHT_RANGE
    return low + (high - low) * np.mean(ranks, axis=0)


def weighted_farthest_point_order(
    features: NDArray[np.float64],
    weights: NDArray[np.float64],
    *,
    n_select: int,
    start: int | None = None,
) -> NDArray[np.int64]:
    """Greedy order maximising ``weight × distance to the nearest pick`` at every step.

    With equal weights this is the greedy farthest-point (k-center) order. Each pick
    updates every row's min-distance in one vectorized step: O(n_select·n·d) time, O(n)
    memory.

    Parameters
    ----------
    features : ndarray of shape (n, d)
        Finite features (validated by the caller).
    weights : ndarray of shape (n,)
        Positive weights.
    n_select : int
        1 ≤ n_select ≤ n.
    start : int or None, default=None
        First row; None picks the highest weight (lowest row among ties).

    Returns
    -------
    ndarray of int64, shape (n_select,)
    """
    first = int(np.argmax(weights)) if start is None else int(start)
    min_sq = np.full(features.shape[0], np.inf)
    order = np.empty(n_select, dtype=np.int64)
    pick = first
    for i in range(n_select):
        order[i] = pick
        np.minimum(min_sq, ((features - features[pick]) ** 2).sum(axis=1), out=min_sq)
        min_sq[pick] = -1.0
        if i + 1 < n_select:
            score = np.where(min_sq >= 0, weights * np.sqrt(np.maximum(min_sq, 0.0)), -1.0)
            pick = int(score.argmax())
    return order
