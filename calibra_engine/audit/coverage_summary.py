"""Dataset-level coverage values (entropy, PCA) with bootstrap CIs over episodes."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics import coverage
from calibra_engine.metrics.fingerprint import column_values
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.reports import MetricSummary
from calibra_engine.stats import bootstrap_statistic_ci

__all__ = ["coverage_summaries", "entropy_summary", "first_component_summary"]

_MAX_MOMENT_ENTRIES = 15_000_000  # per-episode moments for the PCA bootstrap (float64, 120 MB)
_MAX_SAMPLED_STEPS = 200_000
_PCA_TEXT = "variance share of the first principal component of range-normalized actions"


def _row_mean(per_dim: NDArray[np.float64]) -> NDArray[np.float64]:
    finite = np.isfinite(per_dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(finite, per_dim, 0.0).sum(axis=-1) / finite.sum(axis=-1)


def entropy_summary(
    counts: NDArray[np.number], column: str, *, n_resamples: int, rng: int
) -> MetricSummary:
    """``<column>_entropy_bits`` from per-episode histogram counts (n_episodes, d, n_bins).

    The estimate pools every episode's counts. The plug-in entropy of a resample is biased
    low (entropy is concave and a resample holds fewer distinct episodes), so the percentile
    interval can sit wholly below the estimate; the reported interval is the bootstrap's
    width centred on the estimate (a bias-shifted percentile interval). The streaming audit
    calls this with counts gathered chunk by chunk.
    """
    n_episodes, n_dims, n_bins = counts.shape
    flat = counts.reshape(n_episodes, n_dims * n_bins).astype(np.float32, copy=False)

    def statistic(pooled: NDArray) -> NDArray[np.float64]:
        return _row_mean(coverage.entropy_bits_from_counts(pooled.reshape(-1, n_dims, n_bins)))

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


def _moments(batch: EpisodeBatch, scales: DatasetScales) -> tuple[NDArray[np.float64], int] | None:
    """Per-episode [count, Σx, Σxxᵀ] of range-normalized finite actions, or None if too big.

    Above ``_MAX_SAMPLED_STEPS`` steps, every k-th step is used: the interval only needs
    each episode's moments, not every step of it.
    """
    n_dims = batch.action.shape[1]
    n_columns = 1 + n_dims + n_dims * n_dims
    if batch.n_episodes * n_columns > _MAX_MOMENT_ENTRIES:
        return None
    stride = max(1, -(-batch.n_steps // _MAX_SAMPLED_STEPS))
    rows = np.arange(0, batch.n_steps, stride)
    values = column_values(batch, "action")[rows].astype(np.float64) / scales.action_range
    episode = batch.step_episode_position[rows]
    finite = np.isfinite(values).all(axis=1)
    values, episode = values[finite], episode[finite]
    if values.shape[0] == 0:
        return None
    values -= values.mean(axis=0)  # translation-invariant; keeps the sums well conditioned
    table = np.empty((batch.n_episodes, n_columns))
    table[:, 0] = np.bincount(episode, minlength=batch.n_episodes)
    for j in range(n_dims):
        table[:, 1 + j] = np.bincount(episode, values[:, j], minlength=batch.n_episodes)
        for k in range(n_dims):
            products = values[:, j] * values[:, k]
            table[:, 1 + n_dims + j * n_dims + k] = np.bincount(
                episode, products, minlength=batch.n_episodes
            )
    return table, n_dims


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
    moments: NDArray[np.float64],
    *,
    n_resamples: int,
    rng: int,
    estimate: float | None = None,
) -> MetricSummary:
    """``pca_explained_variance_1`` from per-episode moments (n_episodes, 1 + d + d²).

    ``estimate`` defaults to the share computed from the pooled moments; the interval
    resamples episodes' moments and is NaN past ~120 MB of them.
    """
    n_dims = round((-1 + float(np.sqrt(1 + 4 * (moments.shape[1] - 1)))) / 2)
    total = moments.sum(axis=0, dtype=np.float64)[None, :]
    if estimate is None:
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
        _PCA_TEXT,
    )


def _pca(batch: EpisodeBatch, scales: DatasetScales, n_resamples: int, rng: int) -> MetricSummary:
    share = float(coverage.pca_explained_variance(batch, n_components=1, scales=scales)[0])
    moments = _moments(batch, scales)
    if moments is None:  # too many episodes for the moment table: estimate without a CI
        return MetricSummary(
            "pca_explained_variance_1", share, (np.nan, np.nan), "ratio", "coverage", _PCA_TEXT
        )
    return first_component_summary(moments[0], n_resamples=n_resamples, rng=rng, estimate=share)


def coverage_summaries(
    batch: EpisodeBatch, *, scales: DatasetScales, n_resamples: int = 1000, rng: int = 0
) -> dict[str, MetricSummary]:
    """Action/state entropy and first-PCA-component share, each with a 95% bootstrap CI.

    The PCA interval resamples per-episode sufficient statistics (count, sum, second
    moments); it is skipped (NaN bounds) when those would exceed ~120 MB.
    """
    out = {}
    for column in ("action", "state") if batch.state is not None else ("action",):
        counts = coverage.marginal_histograms(batch, column=column).counts
        out[f"{column}_entropy_bits"] = entropy_summary(
            counts, column, n_resamples=n_resamples, rng=rng
        )
    out["pca_explained_variance_1"] = _pca(batch, scales, n_resamples, rng)
    return out
