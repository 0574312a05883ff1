"""Per-episode histogram counts of each dimension on fixed bins, and their percentile range.

Used by :func:`~calibra_engine.metrics.coverage.marginal_histograms` (in memory) and the
streaming audit (chunk by chunk, with the reference sample's range).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics.tail_quantiles import selected_percentiles

__all__ = ["histogram_counts"]

_PERCENTILES = (0.5, 99.5)
_BLOCK_ENTRIES = 1 << 17  # steps × dimensions binned per pass (1 MB float64 temporaries, in cache)
_NARROW = 16  # up to this many dimensions, rows are binned one strided column at a time
_CHUNK_ROWS = 1 << 15  # rows per pass of the narrow path: its temporaries stay in cache
_LONG_COLUMN = 16_384  # from here a column's percentiles come from its tails alone


def _percentile_range(values: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    finite = np.isfinite(values)
    if finite.all() and values.shape[0]:
        if values.shape[0] >= _LONG_COLUMN:  # long columns: select the tails
            return selected_percentiles(values, _PERCENTILES)
        rows = np.ascontiguousarray(values.T)  # (d, n): each dim's partition is one memory run
        low, high = np.percentile(rows, _PERCENTILES, axis=1)
        return low.astype(np.float64), high.astype(np.float64)
    low, high = np.zeros(values.shape[1]), np.zeros(values.shape[1])
    for dim in range(values.shape[1]):  # loop over dimensions only
        kept = values[finite[:, dim], dim]
        if kept.size:
            low[dim], high[dim] = np.percentile(kept, _PERCENTILES)
    return low, high


def histogram_counts(
    values: NDArray,
    offsets: NDArray[np.int64],
    low: NDArray[np.float64],
    high: NDArray[np.float64],
    *,
    n_bins: int = 32,
    groups: NDArray[np.int64] | None = None,
    n_groups: int = 0,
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
    groups : ndarray of shape (n_episodes,), int64, or None, default=None
        Given, the counts of episodes in one group are added into one row: the group's
        (e.g. a bootstrap block's, :func:`~calibra_engine.stats.bootstrap_blocks`), without
        an (n_episodes, d, n_bins) table on the narrow path.
    n_groups : int, default=0
        Rows of the grouped result (groups lie in [0, n_groups)).

    Returns
    -------
    ndarray of shape (n_episodes, d, n_bins), or (n_groups, d, n_bins) with ``groups``, int32
    """
    n_episodes, n_dims = offsets.size - 1, values.shape[1]
    episode = np.repeat(np.arange(n_episodes, dtype=np.int64), np.diff(offsets))
    width = np.asarray(high, np.float64) - low
    narrow = n_dims <= _NARROW and values.shape[0] > _CHUNK_ROWS
    if groups is not None:
        groups = np.asarray(groups, np.int64)
        counts = np.zeros((n_groups, n_dims, n_bins), dtype=np.int32)
        # every chunk of the direct path counts into all n_groups rows; the table path
        # writes each episode's row about twice (zeroed, then counted into)
        n_chunks = -(-values.shape[0] // _CHUNK_ROWS)
        if narrow and n_chunks * n_groups <= 2 * n_episodes:
            _count_narrow(values, groups[episode], low, width, counts)
        else:
            np.add.at(counts, groups, histogram_counts(values, offsets, low, high, n_bins=n_bins))
        return counts
    counts = np.zeros((n_episodes, n_dims, n_bins), dtype=np.int32)
    if narrow:
        _count_narrow(values, episode, low, width, counts)
        return counts
    flat = counts.reshape(n_episodes, n_dims * n_bins)
    empty_range = ~(width > 0)
    bin_base = np.arange(n_dims, dtype=np.int64) * n_bins
    block = max(1, _BLOCK_ENTRIES // max(n_dims, 1))
    buffer = np.empty((min(block, values.shape[0]), n_dims))
    for start in range(0, values.shape[0], block):  # loop over blocks of steps, all dims
        rows = values[start : start + block]
        x = buffer[: rows.shape[0]]
        finite = np.isfinite(rows)
        all_finite = bool(finite.all())
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            np.subtract(rows, low, out=x)  # float64, as (x - low) / width * n_bins
            x /= width
            x *= n_bins
        if empty_range.any():
            x[:, empty_range] = 0.0
        if not all_finite:
            x[~finite] = 0.0
        bins = np.clip(x, 0, n_bins - 1, out=x).astype(np.int64)
        first, last = int(episode[start]), int(episode[start + x.shape[0] - 1])
        bins += (episode[start : start + x.shape[0], None] - first) * (n_dims * n_bins)
        bins += bin_base
        kept = bins.reshape(-1) if all_finite else bins[finite]
        span = last - first + 1
        flat[first : last + 1] += np.bincount(kept, minlength=span * n_dims * n_bins).reshape(
            span, n_dims * n_bins
        )
    return counts


def _count_narrow(values, row, low, width, counts) -> None:
    """:func:`histogram_counts` of few dimensions, in cache-sized chunks of rows.

    A (rows, d) block broadcast against (d,) runs numpy's inner loops d values long; here
    each dimension's strided column is binned on its own (the same float64 operations),
    into one (d, rows) index buffer per chunk, counted by one ``bincount``. ``row`` is the
    result row of each step: its episode (ascending), or its episode's group (any order).
    """
    n_rows, n_dims, n_bins = counts.shape
    flat = counts.reshape(n_rows, n_dims * n_bins)
    x = np.empty(_CHUNK_ROWS)
    index = np.empty((n_dims, _CHUNK_ROWS), dtype=np.int64)
    dim_base = np.arange(n_dims, dtype=np.int64)[:, None] * n_bins
    for start in range(0, values.shape[0], _CHUNK_ROWS):  # loop over chunks of rows
        rows = values[start : start + _CHUNK_ROWS]
        m = rows.shape[0]
        finite = np.isfinite(rows)
        all_finite = bool(finite.all())
        for dim in range(n_dims):  # loop over dimensions only; steps vectorized
            out = x[:m]
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                np.subtract(rows[:, dim], low[dim], out=out)
                out /= width[dim]
                out *= n_bins
            if not width[dim] > 0:
                out[:] = 0.0
            if not all_finite:
                out[~finite[:, dim]] = 0.0
            index[dim, :m] = np.clip(out, 0, n_bins - 1, out=out)  # truncated, as astype
        step_row = row[start : start + m]
        first, last = int(step_row.min()), int(step_row.max())  # a run of rows, or all
        chunk = index[:, :m]
        chunk += (step_row - first) * (n_dims * n_bins)
        chunk += dim_base
        kept = chunk.reshape(-1) if all_finite else chunk[finite.T]
        span = last - first + 1
        flat[first : last + 1] += np.bincount(kept, minlength=span * n_dims * n_bins).reshape(
            span, n_dims * n_bins
        )
