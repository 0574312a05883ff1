"""Dataset-level coverage values (entropy, PCA) with bootstrap CIs over episodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics import coverage
from calibra_engine.metrics.fingerprint import column_values
from calibra_engine.metrics.principal import top_components
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.reports import MetricSummary
from calibra_engine.stats import BootstrapBlocks, bootstrap_blocks, bootstrap_statistic_ci

__all__ = ["coverage_summaries", "entropy_summary", "first_component_summary"]

_MAX_MOMENT_ENTRIES = 15_000_000  # per-episode moments for the PCA bootstrap (float64, 120 MB)
_MAX_SAMPLED_STEPS = 200_000
_RESAMPLE_CHUNK_BYTES = 50 * 2**20  # pooled moments of one chunk of resamples
_PCA_TEXT = "variance share of the first principal component of range-normalized actions"


def _row_mean(per_dim: NDArray[np.float64]) -> NDArray[np.float64]:
    finite = np.isfinite(per_dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(finite, per_dim, 0.0).sum(axis=-1) / finite.sum(axis=-1)


def entropy_summary(
    counts: NDArray[np.number],
    column: str,
    *,
    n_resamples: int,
    rng: int,
    blocks: BootstrapBlocks | None = None,
) -> MetricSummary:
    """``<column>_entropy_bits`` from per-episode histogram counts (n_episodes, d, n_bins).

    With ``blocks`` (:func:`~calibra_engine.stats.bootstrap_blocks` of ``rng``) the counts are
    those of the blocks, (n_blocks, d, n_bins), and the result is the same. The estimate
    pools every episode's counts. The plug-in entropy of a resample is biased
    low (entropy is concave and a resample holds fewer distinct episodes), so the percentile
    interval can sit wholly below the estimate; the reported interval is the bootstrap's
    width centred on the estimate (a bias-shifted percentile interval). The streaming audit
    calls this with counts gathered chunk by chunk.
    """
    n_episodes, n_dims, n_bins = counts.shape
    flat = counts.reshape(n_episodes, n_dims * n_bins).astype(np.float32, copy=False)

    def statistic(pooled: NDArray) -> NDArray[np.float64]:
        return _row_mean(coverage.entropy_bits_from_counts(pooled.reshape(-1, n_dims, n_bins)))

    ci = bootstrap_statistic_ci(flat, statistic, n_resamples=n_resamples, rng=rng, blocks=blocks)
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


BOOTSTRAP_COMPONENTS = 16  # past this many dimensions the interval uses the top-16 subspace
_MAX_SAMPLED_ENTRIES = _MAX_SAMPLED_STEPS * BOOTSTRAP_COMPONENTS


@dataclass(frozen=True)
class MomentLayout:
    """Columns of a per-episode moment table.

    ``n_dims`` columns are moments of the data itself (``directions`` None: the table is
    [count, Σx, Σxxᵀ]) or of its projection on ``n_dims`` top principal directions, in
    which case [Σ‖x‖², Σx] over all ``n_total_dims`` follow so the trace stays exact.
    """

    n_dims: int
    n_total_dims: int
    directions: NDArray[np.float64] | None = None

    @property
    def n_columns(self) -> int:
        extra = 0 if self.directions is None else 1 + self.n_total_dims
        return 1 + self.n_dims + self.n_dims * self.n_dims + extra


def _sampled_rows(batch: EpisodeBatch, scales: DatasetScales):
    """Every k-th finite range-normalized action row (≤ 200,000 rows and ≤ 3.2M values)."""
    n_dims = batch.action.shape[1]
    max_rows = min(_MAX_SAMPLED_STEPS, max(1, _MAX_SAMPLED_ENTRIES // n_dims))
    stride = max(1, -(-batch.n_steps // max_rows))
    rows = np.arange(0, batch.n_steps, stride)
    values = column_values(batch, "action")[rows].astype(np.float64) / scales.action_range
    episode = batch.step_episode_position[rows]
    finite = np.isfinite(values).all(axis=1)
    return values[finite], episode[finite]


def _moments(
    batch: EpisodeBatch, scales: DatasetScales, directions: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], MomentLayout] | None:
    """Per-episode moments of range-normalized finite actions, or None if too big.

    Without ``directions`` (d ≤ 16) the table is [count, Σx, Σxxᵀ]; with ``directions``
    (d, k) it holds the moments of the projection z = x·directions, [count, Σz, Σzzᵀ],
    then Σ‖x‖² and Σx, so its size is linear in d. Above 200,000 steps (or 3.2M values),
    every k-th step is used: the interval only needs each episode's moments.
    """
    n_total = batch.action.shape[1]
    layout = MomentLayout(
        n_total if directions is None else directions.shape[1], n_total, directions
    )
    if batch.n_episodes * layout.n_columns > _MAX_MOMENT_ENTRIES:
        return None
    values, episode = _sampled_rows(batch, scales)
    if values.shape[0] == 0:
        return None
    values -= values.mean(axis=0)  # translation-invariant; keeps the sums well conditioned
    table = np.empty((batch.n_episodes, layout.n_columns))
    if directions is not None:
        head = 1 + layout.n_dims + layout.n_dims**2
        table[:, head] = np.bincount(
            episode, np.einsum("ij,ij->i", values, values), minlength=batch.n_episodes
        )
        table[:, head + 1 :] = _episode_sums(values, episode, batch.n_episodes)
        values = values @ directions
    _fill_second_moments(table, values, episode, batch.n_episodes)
    return table, layout


def _episode_sums(values: NDArray[np.float64], episode: NDArray[np.int64], n_episodes: int):
    """Per-episode column sums of rows sorted by episode, shape (n_episodes, d)."""
    out = np.zeros((n_episodes, values.shape[1]))
    counts = np.bincount(episode, minlength=n_episodes)
    starts = np.cumsum(counts) - counts
    present = counts > 0
    if present.any():
        out[present] = np.add.reduceat(values, starts[present], axis=0)
    return out


def _fill_second_moments(table, values, episode, n_episodes) -> None:
    n_dims = values.shape[1]
    table[:, 0] = np.bincount(episode, minlength=n_episodes)
    for j in range(n_dims):  # loop over dimension pairs only (at most 16 dimensions)
        table[:, 1 + j] = np.bincount(episode, values[:, j], minlength=n_episodes)
        for k in range(j, n_dims):
            products = values[:, j] * values[:, k]
            sums = np.bincount(episode, products, minlength=n_episodes)
            table[:, 1 + n_dims + j * n_dims + k] = sums
            table[:, 1 + n_dims + k * n_dims + j] = sums


def _first_component_share(pooled: NDArray, layout: MomentLayout | int) -> NDArray[np.float64]:
    if not isinstance(layout, MomentLayout):
        layout = MomentLayout(int(layout), int(layout))
    n_dims = layout.n_dims
    n = np.maximum(pooled[:, :1], 1)
    mean = pooled[:, 1 : 1 + n_dims] / n
    head = 1 + n_dims + n_dims * n_dims
    second = pooled[:, 1 + n_dims : head].reshape(-1, n_dims, n_dims) / n[:, :, None]
    covariance = second - mean[:, :, None] * mean[:, None, :]
    eigen = np.linalg.eigvalsh(covariance)
    largest = eigen[:, -1]
    if layout.directions is None:
        total = eigen.sum(axis=1)
    else:
        total = pooled[:, head] / n[:, 0] - np.square(pooled[:, head + 1 :] / n).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, largest / total, np.nan)


def first_component_summary(
    moments: NDArray[np.float64],
    *,
    n_resamples: int,
    rng: int,
    estimate: float | None = None,
    layout: MomentLayout | None = None,
) -> MetricSummary:
    """``pca_explained_variance_1`` from per-episode moments (see :func:`_moments`).

    ``layout`` defaults to the plain [count, Σx, Σxxᵀ] table (n_episodes, 1 + d + d²) that
    the streaming audit gathers; ``estimate`` defaults to the share computed from the
    pooled moments; the interval resamples episodes' moments and is NaN past ~120 MB of
    them. With a projected layout, each resample's first variance is the largest in the
    top-k subspace of the whole data (a lower bound that is tight while the first
    direction is stable) over the resample's exact total variance.
    """
    if layout is None:
        n_dims = round((-1 + float(np.sqrt(1 + 4 * (moments.shape[1] - 1)))) / 2)
        layout = MomentLayout(n_dims, n_dims)
    total = moments.sum(axis=0, dtype=np.float64)[None, :]
    if estimate is None:
        estimate = float(_first_component_share(total, layout)[0]) if total[0, 0] >= 2 else np.nan
    low = high = np.nan
    if moments.size <= _MAX_MOMENT_ENTRIES and total[0, 0] >= 2:
        ci = bootstrap_statistic_ci(
            moments,
            lambda pooled: _first_component_share(pooled, layout),
            n_resamples=n_resamples,
            rng=rng,
            chunk_size=max(1, _RESAMPLE_CHUNK_BYTES // (8 * layout.n_columns)),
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
    n_dims = batch.action.shape[1]
    found = top_components(
        column_values(batch, "action"),
        scales.action_range,
        n_components=min(n_dims, BOOTSTRAP_COMPONENTS),
    )
    share = np.nan
    if found is not None and found.total_variance > 0:
        share = float(found.variances[0] / found.total_variance)
    directions = None
    if n_dims > BOOTSTRAP_COMPONENTS and found is not None:
        directions = found.directions
    moments = None if np.isnan(share) else _moments(batch, scales, directions)
    if moments is None:  # too many episodes for the moment table: estimate without a CI
        return MetricSummary(
            "pca_explained_variance_1", share, (np.nan, np.nan), "ratio", "coverage", _PCA_TEXT
        )
    table, layout = moments
    return first_component_summary(
        table, n_resamples=n_resamples, rng=rng, estimate=share, layout=layout
    )


def coverage_summaries(
    batch: EpisodeBatch, *, scales: DatasetScales, n_resamples: int = 1000, rng: int = 0
) -> dict[str, MetricSummary]:
    """Action/state entropy and first-PCA-component share, each with a 95% bootstrap CI.

    The PCA interval resamples per-episode sufficient statistics (count, sum, second
    moments; past 16 dimensions those of the projection on the top 16 components plus the
    per-dimension sums for the trace, so memory is linear in d); it is skipped (NaN
    bounds) when those would exceed ~120 MB.
    """
    out = {}
    for column in ("action", "state") if batch.state is not None else ("action",):
        # above 2,000 episodes counted straight into the bootstrap's blocks: no per-episode table
        blocks = bootstrap_blocks(batch.n_episodes, rng=rng)
        counts = coverage.marginal_histograms(
            batch,
            column=column,
            groups=None if blocks is None else blocks.of_episode,
            n_groups=0 if blocks is None else blocks.n_blocks,
        ).counts
        out[f"{column}_entropy_bits"] = entropy_summary(
            counts, column, n_resamples=n_resamples, rng=rng, blocks=blocks
        )
    out["pca_explained_variance_1"] = _pca(batch, scales, n_resamples, rng)
    return out
