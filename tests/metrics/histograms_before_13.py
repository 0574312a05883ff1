"""Histogram counting as it stood before the #13 row-block rewrite (frozen reference).

The tests compare :func:`calibra_engine.metrics.histograms.histogram_counts` with these
functions bit for bit; do not edit them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_BLOCK_ENTRIES = 1 << 21
_FEW_STEPS = 4096
_NARROW = 16
_BLOCK_VALUES = 1 << 24


def columns(values):
    n_dims = values.shape[1]
    if n_dims <= _NARROW:
        for dim in range(n_dims):
            yield dim, values[:, dim]
        return
    width = max(1, min(_NARROW, _BLOCK_VALUES // max(values.shape[0], 1)))
    for first in range(0, n_dims, width):
        block = np.ascontiguousarray(values[:, first : first + width].T)
        for offset, column in enumerate(block):
            yield first + offset, column


def histogram_counts(
    values: NDArray,
    offsets: NDArray[np.int64],
    low: NDArray[np.float64],
    high: NDArray[np.float64],
    *,
    n_bins: int = 32,
) -> NDArray[np.int32]:
    """Per-episode counts on ``n_bins`` equal bins over ``[low, high]`` per dimension.

    Outliers land in the edge bins, a dimension with an empty range (constant) in bin 0;
    non-finite values are not counted. :func:`marginal_histograms` takes the range from the
    data; the streaming audit passes the range of its reference sample.

    Parameters
    ----------
    values : ndarray of shape (n_steps, d)
    offsets : ndarray of shape (n_episodes + 1,)
    low, high : ndarray of shape (d,)
    n_bins : int, default=32

    Returns
    -------
    ndarray of shape (n_episodes, d, n_bins), int32
    """
    n_episodes, n_dims = offsets.size - 1, values.shape[1]
    episode = np.repeat(np.arange(n_episodes, dtype=np.int64), np.diff(offsets))
    counts = np.empty((n_episodes, n_dims, n_bins), dtype=np.int32)
    # many steps: one dimension per pass is fastest; few steps: a block of dimensions per pass
    n_steps = max(values.shape[0], 1)
    if n_steps >= _FEW_STEPS:
        _count_by_dimension(values, episode * n_bins, low, high, counts)
        return counts
    block = max(1, _BLOCK_ENTRIES // n_steps)
    for first in range(0, n_dims, block):  # loop over blocks of dimensions; steps vectorized
        dims = slice(first, min(first + block, n_dims))
        x = values[:, dims].astype(np.float64)
        width = high[dims] - low[dims]
        finite = np.isfinite(x)
        all_finite = bool(finite.all())
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            x -= low[dims]  # in place, same operations as (x - low) / width * n_bins
            x /= width
            x *= n_bins
        if not (width > 0).all():
            x[:, ~(width > 0)] = 0.0
        if not all_finite:
            x[~finite] = 0.0
        bins = np.clip(x, 0, n_bins - 1, out=x).astype(np.int64)
        n_block = x.shape[1]
        if n_block == 1:
            bins = bins[:, 0] + episode * n_bins
            finite = finite[:, 0]
        else:
            bins += (episode[:, None] * n_block + np.arange(n_block)) * n_bins
        kept = bins if all_finite else bins[finite]
        flat = np.bincount(kept.reshape(-1), minlength=n_episodes * n_block * n_bins)
        counts[:, dims, :] = flat.reshape(n_episodes, n_block, n_bins)
    return counts


def _count_by_dimension(values, episode_bins, low, high, counts) -> None:
    """:func:`histogram_counts` one dimension at a time into ``counts``, in one buffer.

    The same float64 operations as the block path ((x - low) / width * n_bins, clipped,
    truncated), with the float32 → float64 conversion fused into the subtraction.
    """
    n_episodes, _, n_bins = counts.shape
    x = np.empty(values.shape[0])
    all_finite = bool(np.isfinite(values).all())
    for dim, column in columns(values):  # loop over dimensions only; steps vectorized
        width = high[dim] - low[dim]
        finite = None if all_finite else np.isfinite(column)
        finite = None if finite is None or finite.all() else finite
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            np.subtract(column, low[dim], out=x)
            x /= width
            x *= n_bins
        if not width > 0:
            x[:] = 0.0
        if finite is not None:
            x[~finite] = 0.0
        bins = np.clip(x, 0, n_bins - 1, out=x).astype(np.int64)
        bins += episode_bins
        kept = bins if finite is None else bins[finite]
        counts[:, dim, :] = np.bincount(kept, minlength=n_episodes * n_bins).reshape(
            n_episodes, n_bins
        )
