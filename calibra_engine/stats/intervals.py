"""Bootstrap intervals of means over episodes, vectorized with resample-count matrices.

Every interval resamples *episodes* (never steps): a chunk of resamples is an
``(n_resamples_chunk, n_episodes)`` matrix of multinomial counts (how often each episode
is drawn), and a resampled mean is that matrix times the per-episode vector. Chunks keep
the matrix near 50 MB for any number of episodes; the draws do not depend on the chunk
size, so a seed gives the same interval however it is chunked.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import OptionError

__all__ = [
    "BootstrapCI",
    "bootstrap_diff_ci",
    "bootstrap_mean_ci",
    "resample_counts",
]

_CHUNK_BYTES = 50 * 2**20


@dataclass(frozen=True)
class BootstrapCI:
    """A percentile bootstrap confidence interval.

    Attributes
    ----------
    estimate, low, high : float or ndarray of shape (k,)
        Point estimate on all episodes and the interval bounds; arrays when the input
        had k columns. NaN where no finite episode exists.
    n_resamples : int
    seed : int or None
        The integer seed, or None when a ``np.random.Generator`` was passed.
    confidence : float
        Nominal coverage, e.g. 0.95.
    n_episodes : int or ndarray of shape (k,)
        Episodes that entered the estimate (non-finite values excluded).
    """

    estimate: float | NDArray[np.float64]
    low: float | NDArray[np.float64]
    high: float | NDArray[np.float64]
    n_resamples: int
    seed: int | None
    confidence: float
    n_episodes: int | NDArray[np.int64]


def _generator(rng: np.random.Generator | int) -> tuple[np.random.Generator, int | None]:
    if isinstance(rng, np.random.Generator):
        return rng, None
    return np.random.default_rng(int(rng)), int(rng)


def _check(n_resamples: int, confidence: float) -> None:
    if n_resamples < 1:
        raise OptionError(f"n_resamples must be at least 1; found {n_resamples}")
    if not 0.0 < confidence < 1.0:
        raise OptionError(f"confidence must be in (0, 1); found {confidence}")


def resample_counts(
    n_episodes: int,
    *,
    n_resamples: int = 1000,
    rng: np.random.Generator,
    chunk_size: int | None = None,
) -> Iterator[NDArray[np.float64]]:
    """Yield chunks of bootstrap resample counts.

    Row ``r`` counts how often each episode is drawn in ``n_episodes`` draws with
    replacement, i.e. one Multinomial(n_episodes, 1/n_episodes) vector. It is built from
    uniform draws and a per-row ``np.bincount``, which has the same distribution as
    ``rng.multinomial`` and is several times faster at 100k episodes.

    Parameters
    ----------
    n_episodes : int
    n_resamples : int, default=1000
    rng : numpy.random.Generator
    chunk_size : int or None, default=None
        Resamples per chunk; None keeps a chunk near 50 MB.

    Yields
    ------
    ndarray of shape (n_chunk, n_episodes), float64
        Rows sum to ``n_episodes``.
    """
    for draws in _draw_chunks(n_episodes, n_resamples, rng, chunk_size):
        counts = np.empty(draws.shape)
        for row in range(draws.shape[0]):  # loop over resamples, never episodes or steps
            counts[row] = np.bincount(draws[row], minlength=n_episodes)
        yield counts


def _draw_chunks(
    n_episodes: int, n_resamples: int, rng: np.random.Generator, chunk_size: int | None
) -> Iterator[NDArray[np.integer]]:
    """Chunks (n_chunk, n_episodes) of episode positions drawn uniformly with replacement."""
    if chunk_size is None:
        chunk_size = max(1, _CHUNK_BYTES // (8 * max(n_episodes, 1)))
    dtype = np.int32 if n_episodes < 2**31 else np.int64
    for start in range(0, n_resamples, chunk_size):
        n_rows = min(chunk_size, n_resamples - start)
        yield rng.integers(0, n_episodes, size=(n_rows, n_episodes), dtype=dtype)


def _percentile_interval(
    samples: NDArray[np.float64], confidence: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Percentile bounds per column of ``samples`` (n_resamples, k), ignoring NaN rows."""
    ordered = np.sort(samples, axis=0)  # NaN sorts last
    n_finite = (~np.isnan(ordered)).sum(axis=0)
    bounds = []
    for quantile in ((1 - confidence) / 2, (1 + confidence) / 2):
        position = quantile * np.maximum(n_finite - 1, 0)
        below = np.floor(position).astype(np.int64)
        above = np.minimum(below + 1, np.maximum(n_finite - 1, 0))
        columns = np.arange(ordered.shape[1])
        low_value, high_value = ordered[below, columns], ordered[above, columns]
        with np.errstate(invalid="ignore"):
            value = low_value + (position - below) * (high_value - low_value)
        value = np.where(position == below, low_value, value)  # exact at the order statistics
        bounds.append(np.where(n_finite > 0, value, np.nan))
    return bounds[0], bounds[1]


def _as_columns(values: NDArray) -> tuple[NDArray[np.float64], bool]:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim not in (1, 2):
        raise OptionError(f"values must be (n_episodes,) or (n_episodes, k); found {array.shape}")
    return (array[:, None], True) if array.ndim == 1 else (array, False)


def _resampled_means(
    columns: NDArray[np.float64],
    *,
    n_resamples: int,
    rng: np.random.Generator,
    chunk_size: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Estimate (k,), resampled means (n_resamples, k) and finite counts (k,)."""
    columns = columns[np.isfinite(columns).any(axis=1)]  # drop episodes with nothing finite
    finite = np.isfinite(columns)
    n_finite = finite.sum(axis=0)
    # centre on one observed value per column: exact zero width on constant input
    centre = columns[finite.argmax(axis=0), np.arange(columns.shape[1])] if columns.size else 0.0
    centre = np.where(n_finite > 0, centre, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        centred = np.where(finite, columns - centre, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        estimate = centred.sum(axis=0) / n_finite + centre
    estimate = np.where(n_finite > 0, estimate, np.nan)
    means = np.full((n_resamples, columns.shape[1]), np.nan)
    if columns.shape[0] == 0:
        return estimate, means, n_finite
    weight_of_finite = finite.astype(np.float64)
    by_gather = columns.shape[1] <= 2  # gathering beats building counts for few columns
    done = 0
    for draws in _draw_chunks(columns.shape[0], n_resamples, rng, chunk_size):
        if by_gather:
            sums = _gather_sums(draws, centred)
            n_drawn = _gather_sums(draws, weight_of_finite, all_ones=finite.all(axis=0))
        else:
            counts = np.stack([np.bincount(row, minlength=columns.shape[0]) for row in draws])
            sums, n_drawn = counts @ centred, counts @ weight_of_finite
        with np.errstate(invalid="ignore", divide="ignore"):
            means[done : done + draws.shape[0]] = sums / n_drawn + centre
        done += draws.shape[0]
    return estimate, means, n_finite


def _gather_sums(
    draws: NDArray[np.integer],
    columns: NDArray[np.float64],
    *,
    all_ones: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Per-resample sums of each column over the drawn episodes, shape (n_chunk, k)."""
    out = np.empty((draws.shape[0], columns.shape[1]))
    for j in range(columns.shape[1]):  # loop over (at most two) columns
        if all_ones is not None and all_ones[j]:
            out[:, j] = draws.shape[1]
        else:
            out[:, j] = np.ascontiguousarray(columns[:, j])[draws].sum(axis=1)
    return out


def _result(
    estimate: NDArray[np.float64],
    samples: NDArray[np.float64],
    n_used: NDArray[np.int64] | int,
    *,
    squeeze: bool,
    confidence: float,
    seed: int | None,
) -> BootstrapCI:
    low, high = _percentile_interval(samples, confidence)
    if squeeze:
        n_first = int(np.ravel(n_used)[0])
        return BootstrapCI(
            float(estimate[0]),
            float(low[0]),
            float(high[0]),
            samples.shape[0],
            seed,
            confidence,
            n_first,
        )
    return BootstrapCI(estimate, low, high, samples.shape[0], seed, confidence, n_used)


def bootstrap_mean_ci(
    values: NDArray,
    *,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
    chunk_size: int | None = None,
) -> BootstrapCI:
    """Percentile bootstrap CI of the mean of a per-episode metric, resampling episodes.

    Non-finite values (NaN, ±inf) are excluded: an episode without a value does not count
    in the mean or in its resamples. With k columns, each column excludes its own
    non-finite entries while all columns share the same resampled episodes.

    Parameters
    ----------
    values : ndarray of shape (n_episodes,) or (n_episodes, k)
    n_resamples : int, default=1000
    confidence : float, default=0.95
    rng : numpy.random.Generator or int, default=0
        Seed or generator; an int seed is recorded in the result.
    chunk_size : int or None, default=None
        Resamples per chunk (None: ~50 MB of counts per chunk); results do not depend on it.

    Returns
    -------
    BootstrapCI
        Scalars for 1-D ``values``, arrays of shape (k,) otherwise.

    Raises
    ------
    OptionError
        ``n_resamples`` < 1, ``confidence`` outside (0, 1) or ``values`` not 1-D/2-D.

    References
    ----------
    Efron & Tibshirani (1993), *An Introduction to the Bootstrap*, ch. 13 (percentile
    interval).
    """
    _check(n_resamples, confidence)
    columns, squeeze = _as_columns(values)
    generator, seed = _generator(rng)
    estimate, means, n_used = _resampled_means(
        columns, n_resamples=n_resamples, rng=generator, chunk_size=chunk_size
    )
    return _result(estimate, means, n_used, squeeze=squeeze, confidence=confidence, seed=seed)


def bootstrap_diff_ci(
    a: NDArray,
    b: NDArray,
    *,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
    chunk_size: int | None = None,
) -> BootstrapCI:
    """Percentile bootstrap CI of ``mean(a) - mean(b)`` for two independent datasets.

    The episodes of ``a`` and of ``b`` are resampled independently (``a`` first, from
    the same generator); non-finite values are excluded as in :func:`bootstrap_mean_ci`.

    Parameters
    ----------
    a : ndarray of shape (n_episodes_a,) or (n_episodes_a, k)
    b : ndarray of shape (n_episodes_b,) or (n_episodes_b, k)
        Same number of columns as ``a``.
    n_resamples, confidence, rng, chunk_size
        As in :func:`bootstrap_mean_ci`.

    Returns
    -------
    BootstrapCI
        ``n_episodes`` counts the episodes of ``a`` plus those of ``b``.

    Raises
    ------
    OptionError
        Options out of range or column counts that differ.
    """
    _check(n_resamples, confidence)
    columns_a, squeeze = _as_columns(a)
    columns_b, _ = _as_columns(b)
    if columns_a.shape[1] != columns_b.shape[1] or np.ndim(a) != np.ndim(b):
        raise OptionError(
            f"a and b must have the same columns; found shapes {np.shape(a)} and {np.shape(b)}"
        )
    generator, seed = _generator(rng)
    kwargs = {"n_resamples": n_resamples, "rng": generator, "chunk_size": chunk_size}
    estimate_a, means_a, used_a = _resampled_means(columns_a, **kwargs)
    estimate_b, means_b, used_b = _resampled_means(columns_b, **kwargs)
    return _result(
        estimate_a - estimate_b,
        means_a - means_b,
        used_a + used_b,
        squeeze=squeeze,
        confidence=confidence,
        seed=seed,
    )
