"""Dataset-level metrics: means of per-episode values with 95% bootstrap CIs over episodes."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.registry import DATASET_METRICS
from calibra_engine.reports import MetricSummary
from calibra_engine.stats import block_sums, resample_counts

__all__ = ["DATASET_METRICS", "summarize_episode_values"]


def _bootstrap_means(
    table: NDArray[np.float64], *, n_resamples: int, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Percentile 95% CI of the NaN-excluding mean of every column of ``table``."""
    valid = np.isfinite(table)
    n_metrics = table.shape[1]
    sums = block_sums(np.hstack([np.where(valid, table, 0.0), valid]), rng=rng)
    means = []
    for weights in resample_counts(sums.shape[0], n_resamples=n_resamples, rng=rng):
        pooled = weights @ sums
        with np.errstate(invalid="ignore", divide="ignore"):
            means.append(pooled[:, :n_metrics] / pooled[:, n_metrics:])
    resampled = np.concatenate(means)
    with np.errstate(invalid="ignore"):
        low = np.array([_finite_percentile(resampled[:, k], 2.5) for k in range(table.shape[1])])
        high = np.array([_finite_percentile(resampled[:, k], 97.5) for k in range(table.shape[1])])
    return low, high


def _finite_percentile(values: NDArray[np.float64], q: float) -> float:
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else np.nan


def summarize_episode_values(
    values: Mapping[str, NDArray[np.float64]],
    *,
    n_resamples: int = 1000,
    rng: np.random.Generator | int = 0,
) -> dict[str, MetricSummary]:
    """Mean over episodes with a 95% percentile bootstrap CI for each of DATASET_METRICS.

    Episodes (never steps) are resampled: one block of resample counts is applied to all
    metrics at once as a matrix product (above 2,000 episodes, to random blocks of episodes;
    see :func:`calibra_engine.stats.block_sums`). NaN values (e.g. LDLJ of a 2-step episode) are
    excluded from that metric's mean.

    Parameters
    ----------
    values : mapping of str to ndarray of shape (n_episodes,)
        Per-episode values (must hold every source named in DATASET_METRICS that exists).
    n_resamples : int, default=1000
    rng : Generator or int, default=0

    Returns
    -------
    dict of str to MetricSummary
    """
    rng = np.random.default_rng(rng)
    names = [n for n, (source, *_) in DATASET_METRICS.items() if source in values]
    table = np.column_stack([values[DATASET_METRICS[n][0]] for n in names]).astype(np.float64)
    table[np.isinf(table)] = np.nan
    estimate = np.array([_nanmean(table[:, k]) for k in range(table.shape[1])])
    low, high = _bootstrap_means(table, n_resamples=n_resamples, rng=rng)
    out = {}
    for k, name in enumerate(names):
        _, unit, axis, description = DATASET_METRICS[name]
        out[name] = MetricSummary(
            name, float(estimate[k]), (float(low[k]), float(high[k])), unit, axis, description
        )
    return out


def _nanmean(values: NDArray[np.float64]) -> float:
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else np.nan
