"""Coverage: how much of the action/state space a dataset spans, and how novel each episode is.

Entropies come from fixed-range histograms of each dimension's marginal, kept per episode
so the bootstrap can resample episodes (pooled counts = resample counts @ per-episode
counts). PCA takes the top components of range-normalized steps at cost linear in d; novelty is the distance
to the nearest other episode in fingerprint space.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics.fingerprint import column_range, column_values, fingerprint_neighbors
from calibra_engine.metrics.histograms import _percentile_range, histogram_counts
from calibra_engine.metrics.principal import top_components
from calibra_engine.metrics.scales import DatasetScales, dataset_scales
from calibra_engine.stats import BootstrapCI, bootstrap_statistic_ci

__all__ = [
    "EntropyBits",
    "EntropyCI",
    "MarginalHistograms",
    "action_entropy_bits",
    "entropy_bits_from_counts",
    "entropy_bootstrap",
    "episode_novelty",
    "histogram_counts",
    "marginal_histograms",
    "pca_explained_variance",
    "state_entropy_bits",
]


@dataclass(frozen=True)
class MarginalHistograms:
    """Per-episode histogram counts of every dimension on shared, fixed bins.

    Attributes
    ----------
    counts : ndarray of shape (n_episodes, d, n_bins), int32
        Finite steps of episode ``e`` whose dimension ``j`` falls in each bin; values
        outside ``[low, high]`` are counted in the first or last bin.
    low, high : ndarray of shape (d,)
        Bin range per dimension: the dataset's 0.5th and 99.5th percentiles.
    """

    counts: NDArray[np.int32]
    low: NDArray[np.float64]
    high: NDArray[np.float64]


@dataclass(frozen=True)
class EntropyBits:
    """Marginal entropy of a column.

    Attributes
    ----------
    per_dim_bits : ndarray of shape (d,)
        Entropy of each dimension's histogram, in bits, in [0, log2(n_bins)].
    mean_bits : float
        Mean of ``per_dim_bits``.
    """

    per_dim_bits: NDArray[np.float64]
    mean_bits: float


@dataclass(frozen=True)
class EntropyCI:
    """Bootstrap intervals (over episodes) of :class:`EntropyBits`."""

    per_dim_bits: BootstrapCI
    mean_bits: BootstrapCI


def marginal_histograms(
    batch: EpisodeBatch,
    *,
    n_bins: int = 32,
    column: str = "action",
    groups: NDArray[np.int64] | None = None,
    n_groups: int = 0,
) -> MarginalHistograms:
    """Per-episode counts of each dimension on ``n_bins`` equal bins over a fixed range.

    The range of dimension ``j`` is the dataset's [0.5, 99.5] percentile interval, so a
    few outliers do not stretch the bins; outliers land in the edge bins. A dimension with
    an empty range (constant) puts every step in bin 0. Non-finite values are not counted.

    Parameters
    ----------
    batch : EpisodeBatch
    n_bins : int, default=32
    column : str, default="action"
    groups, n_groups
        Given, ``counts`` has one row per group of episodes (see
        :func:`~calibra_engine.metrics.histograms.histogram_counts`).

    Returns
    -------
    MarginalHistograms
        ``counts`` takes n_episodes × d × n_bins × 4 bytes (90 MB at 100k episodes, 7
        dimensions and 32 bins), n_groups × d × n_bins × 4 with ``groups``.

    Raises
    ------
    OptionError
        ``n_bins`` < 1.
    """
    if n_bins < 1:
        raise OptionError(f"n_bins must be at least 1; found {n_bins}")
    values = column_values(batch, column)
    low, high = _percentile_range(values)
    counts = histogram_counts(
        values, batch.offsets, low, high, n_bins=n_bins, groups=groups, n_groups=n_groups
    )
    return MarginalHistograms(counts, low, high)


def entropy_bits_from_counts(counts: NDArray) -> NDArray[np.float64]:
    """Shannon entropy in bits of histograms along the last axis.

    Parameters
    ----------
    counts : ndarray of shape (..., n_bins)
        Non-negative counts (or weights).

    Returns
    -------
    ndarray of shape (...)
        ``-sum p log2 p`` with ``p = counts / counts.sum()``; NaN for an empty histogram.
    """
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = counts / total
        log_p = np.zeros_like(p)
        np.log2(p, out=log_p, where=p > 0)  # 0 where p is 0 (or NaN: masked below)
        p *= log_p  # p log2 p, and 0 where p is 0
    bits = -p.sum(axis=-1)
    return np.where(total[..., 0] > 0, np.maximum(bits, 0.0), np.nan)


def action_entropy_bits(
    batch: EpisodeBatch, *, n_bins: int = 32, column: str = "action"
) -> EntropyBits:
    """Marginal entropy of each action dimension, in bits.

    A histogram estimate (not a KDE): ``n_bins`` equal bins over the dataset's [0.5, 99.5]
    percentile range of each dimension (see :func:`marginal_histograms`), pooled over all
    steps. Because the range is the data's own, the value is scale-free (the same for
    radians and servo ticks). Uniform data over ``K`` bins gives ``log2 K`` bits.

    Parameters
    ----------
    batch : EpisodeBatch
    n_bins : int, default=32
        32 bins put the maximum at 5 bits.
    column : str, default="action"

    Returns
    -------
    EntropyBits

    References
    ----------
    Shannon (1948), "A Mathematical Theory of Communication", Bell Syst. Tech. J. 27.
    """
    counts = marginal_histograms(batch, n_bins=n_bins, column=column).counts
    per_dim = entropy_bits_from_counts(counts.sum(axis=0, dtype=np.int64))
    return EntropyBits(per_dim, float(_row_mean(per_dim)))


def state_entropy_bits(batch: EpisodeBatch, *, n_bins: int = 32) -> EntropyBits | None:
    """:func:`action_entropy_bits` of the state column; None when the batch has no state."""
    if batch.state is None:
        return None
    return action_entropy_bits(batch, n_bins=n_bins, column="state")


def _row_mean(per_dim: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean over the last axis of the finite entries; NaN where there are none."""
    finite = np.isfinite(per_dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(finite, per_dim, 0.0).sum(axis=-1) / finite.sum(axis=-1)


def entropy_bootstrap(
    batch: EpisodeBatch,
    *,
    n_bins: int = 32,
    column: str = "action",
    n_resamples: int = 1000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
    chunk_size: int | None = None,
) -> EntropyCI:
    """Bootstrap CIs over episodes of the per-dimension and mean marginal entropy.

    Each resample pools the per-episode histograms with its resample counts (a matrix
    product in float32, exact for counts below 2**24) and recomputes the entropies on the
    same bins. Entropy is concave, so resampled values sit slightly below the plug-in
    estimate on average and the percentile interval can lie just below it.

    Parameters
    ----------
    batch : EpisodeBatch
    n_bins : int, default=32
    column : str, default="action"
    n_resamples, confidence, rng, chunk_size
        As in :func:`calibra_engine.stats.bootstrap_mean_ci`.

    Returns
    -------
    EntropyCI
    """
    counts = marginal_histograms(batch, n_bins=n_bins, column=column).counts
    n_dims = counts.shape[1]
    flat = counts.reshape(batch.n_episodes, n_dims * n_bins).astype(np.float32)

    def statistic(pooled: NDArray) -> NDArray[np.float64]:
        per_dim = entropy_bits_from_counts(pooled.reshape(-1, n_dims, n_bins))
        return np.column_stack([per_dim, _row_mean(per_dim)])

    ci = bootstrap_statistic_ci(
        flat,
        statistic,
        n_resamples=n_resamples,
        confidence=confidence,
        rng=rng,
        chunk_size=chunk_size,
    )
    per_dim = replace(ci, estimate=ci.estimate[:n_dims], low=ci.low[:n_dims], high=ci.high[:n_dims])
    mean = replace(
        ci,
        estimate=float(ci.estimate[n_dims]),
        low=float(ci.low[n_dims]),
        high=float(ci.high[n_dims]),
    )
    return EntropyCI(per_dim, mean)


def pca_explained_variance(
    batch: EpisodeBatch,
    *,
    n_components: int = 5,
    column: str = "action",
    scales: DatasetScales | None = None,
) -> NDArray[np.float64]:
    """Fraction of the per-step variance explained by the top principal components.

    Steps are divided by the dataset range scale per dimension (so servo ticks and radians
    weigh alike) and the top eigenvalues of their covariance, computed in float64 over
    finite steps, are divided by its trace. Collinear points give ``[1.0, 0.0, ...]``.
    Cost is linear in d: the d×d covariance is formed only up to 512 dimensions, past
    that the Gram matrix of the steps or a randomized SVD gives the top components
    (:func:`calibra_engine.metrics.principal.top_components`).

    Parameters
    ----------
    batch : EpisodeBatch
    n_components : int, default=5
    column : str, default="action"
    scales : DatasetScales or None, default=None
        Measured on ``batch`` when None.

    Returns
    -------
    ndarray of shape (min(n_components, d),)
        Descending; NaN everywhere when the steps have no variance.

    References
    ----------
    Jolliffe (2002), *Principal Component Analysis*, 2nd ed., ch. 1.
    """
    if n_components < 1:
        raise OptionError(f"n_components must be at least 1; found {n_components}")
    values = column_values(batch, column)
    scales = dataset_scales(batch) if scales is None else scales
    n_keep = min(n_components, values.shape[1])
    found = top_components(
        values, column_range(scales, column, values.shape[1]), n_components=n_keep
    )
    if found is None or not found.total_variance > 0:
        return np.full(n_keep, np.nan)
    shares = np.zeros(n_keep)  # fewer finite steps than components: the rest explain 0
    shares[: found.variances.size] = found.variances / found.total_variance
    return shares


def episode_novelty(fingerprints: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance of each episode to its nearest other episode, over the median such distance.

    1.0 is a typical episode, values well above 1 are episodes unlike any other. Distances
    come from :func:`~calibra_engine.metrics.fingerprint.fingerprint_neighbors` (k-d tree over a
    PCA projection, candidates re-ranked exactly; approximate in high dimensions, never
    an N×N matrix).

    Parameters
    ----------
    fingerprints : ndarray of shape (n_episodes, n_features)
        E.g. :func:`~calibra_engine.metrics.fingerprint.trajectory_fingerprint`.

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN for non-finite fingerprint rows, and everywhere when fewer than two finite rows
        exist or the median distance is 0 (most episodes duplicated).
    """
    distance = fingerprint_neighbors(fingerprints).nearest_distance
    finite = distance[np.isfinite(distance)]
    median = float(np.median(finite)) if finite.size else float("nan")
    if not median > 0:
        return np.full(distance.shape, np.nan)
    return distance / median
