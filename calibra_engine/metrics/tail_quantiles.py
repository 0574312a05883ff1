"""``np.percentile`` and ``np.median`` of long columns without partitioning whole columns.

A 0.5th percentile of a million steps needs the 5,000th and 5,001st smallest values only:
a strided sample bounds them, one comparison pass keeps the values below the bound (~1%),
and only those are partitioned. The two order statistics are then interpolated by
``np.quantile`` itself on a two-element array with the same interpolation weight, so the
result equals ``np.percentile(column, q)`` bit for bit (tests check it); a bound that keeps
too few values falls back to partitioning the whole column. The median is bracketed the
same way from both sides (~5% of the column kept) and averaged by ``np.median`` itself.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["columns", "selected_median", "selected_percentiles"]

_NARROW = 16  # float32 dimensions per 64-byte cache line: a strided column reads each once
_BLOCK_VALUES = 1 << 24  # at most 16M values (64 MB of float32) per transposed block
_SAMPLE = 8192  # strided sample per column that places the bounds
_MARGIN = 64  # extra sample ranks past the target: the bound holds with a wide margin
_MIDDLE_MARGIN = 256  # sample ranks either side of the median (~6 standard deviations)


def _order_statistics(column: NDArray, ranks: NDArray[np.int64]) -> NDArray:
    """``np.sort(column)[ranks]`` for ranks all near one end of the column, exactly."""
    n = column.size
    sample = column[:: max(1, n // _SAMPLE)]
    from_top = ranks.min() >= n // 2
    depth = int((n - 1 - ranks.min()) if from_top else ranks.max()) + 1  # values needed
    at = min(sample.size - 1, -(-depth * sample.size // n) * 2 + _MARGIN)
    if from_top:
        bound = np.partition(sample, sample.size - 1 - at)[sample.size - 1 - at]
        kept = column[column >= bound]
    else:
        bound = np.partition(sample, at)[at]
        kept = column[column <= bound]
    if kept.size < depth:  # the sample misled the bound: the whole column
        kept = column
    inside = ranks - (n - kept.size) if from_top else ranks  # ranks among the kept values
    return np.partition(kept, inside)[inside]


def columns(values: NDArray) -> Iterator[tuple[int, NDArray]]:
    """``(dim, values[:, dim])`` for every dimension, read cache-friendly.

    Up to 16 dimensions a row fits a cache line, so each strided column is yielded as is;
    wider, blocks of up to 16 dimensions (and 2^24 values) are transposed into contiguous
    rows, instead of reading one cache line per value of every column.
    """
    n_dims = values.shape[1]
    if n_dims <= _NARROW:
        for dim in range(n_dims):  # loop over dimensions only
            yield dim, values[:, dim]
        return
    width = max(1, min(_NARROW, _BLOCK_VALUES // max(values.shape[0], 1)))
    for first in range(0, n_dims, width):  # loop over blocks of dimensions
        block = np.ascontiguousarray(values[:, first : first + width].T)
        for offset, column in enumerate(block):
            yield first + offset, column


def _wide_order_statistics(values: NDArray, ranks: NDArray[np.int64]) -> NDArray:
    """:func:`_order_statistics` of every column of (n, d) ``values`` at once, shape (2, d).

    The same strided sample, bound and kept values per column as the column-wise path,
    found with one comparison pass over the rows instead of a transposed copy per block of
    columns; the kept values are grouped by column (order within a column does not matter
    to a partition).
    """
    n, n_dims = values.shape
    sample = values[:: max(1, n // _SAMPLE)]
    from_top = ranks.min() >= n // 2
    depth = int((n - 1 - ranks.min()) if from_top else ranks.max()) + 1  # values needed
    at = min(sample.shape[0] - 1, -(-depth * sample.shape[0] // n) * 2 + _MARGIN)
    at = sample.shape[0] - 1 - at if from_top else at
    bound = np.partition(sample, at, axis=0)[at]
    flat = np.flatnonzero(values >= bound if from_top else values <= bound)
    dims = flat % n_dims
    small = dims.astype(np.int16) if n_dims <= np.iinfo(np.int16).max else dims
    order = np.argsort(small, kind="stable")  # a radix sort for 16-bit keys
    kept_values = values.ravel()[flat[order]]
    ends = np.cumsum(np.bincount(dims, minlength=n_dims))
    out = np.empty((ranks.size, n_dims), dtype=values.dtype)
    for dim in range(n_dims):  # loop over dimensions only; the passes above are vectorized
        kept = kept_values[ends[dim - 1] if dim else 0 : ends[dim]]
        if kept.size < depth:  # the sample misled the bound: the whole column
            kept = np.ascontiguousarray(values[:, dim])
        inside = ranks - (n - kept.size) if from_top else ranks
        out[:, dim] = np.partition(kept, inside)[inside]
    return out


def selected_percentiles(values: NDArray, q: Sequence[float]) -> tuple[NDArray[np.float64], ...]:
    """``np.percentile(values, q, axis=0)`` (linear) of finite columns, as float64 rows.

    Parameters
    ----------
    values : ndarray of shape (n_rows, d)
        Finite values, any float dtype.
    q : sequence of float
        Percentiles in [0, 100].

    Returns
    -------
    tuple of ndarray of shape (d,), one per percentile
    """
    n_rows, n_dims = values.shape
    virtual = (n_rows - 1) * (np.asarray(q, dtype=np.float64) / 100)  # as np.percentile
    previous = np.floor(virtual).astype(np.int64)
    following = np.minimum(previous + 1, n_rows - 1)
    weight = virtual - previous
    out = np.empty((len(q), n_dims))
    if n_dims > _NARROW:  # wide rows: select all dimensions at once, no transposed copies
        for i in range(len(q)):
            pair = _wide_order_statistics(values, np.array([previous[i], following[i]]))
            out[i] = np.quantile(pair, weight[i], axis=0)  # the same interpolation per column
        return tuple(out)
    for dim, column in columns(values):  # loop over dimensions only
        column = np.ascontiguousarray(column)
        for i in range(len(q)):  # each percentile's pair of neighbouring order statistics
            pair = _order_statistics(column, np.array([previous[i], following[i]]))
            out[i, dim] = np.quantile(pair, weight[i])
    return tuple(out)


def _middle_statistics(column: NDArray, low_rank: int, high_rank: int) -> NDArray:
    """``np.sort(column)[[low_rank, high_rank]]`` for ranks near the middle, exactly."""
    n = column.size
    sample = np.sort(column[:: max(1, n // _SAMPLE)])
    below_at = low_rank * sample.size // n - _MIDDLE_MARGIN
    above_at = -(-high_rank * sample.size // n) + _MIDDLE_MARGIN
    if below_at > 0 and above_at < sample.size - 1:
        low, high = sample[below_at], sample[above_at]
        n_below = int(np.count_nonzero(column < low))
        kept = column[(column >= low) & (column <= high)]
        if n_below <= low_rank and n_below + kept.size > high_rank:
            return np.partition(kept, [low_rank - n_below, high_rank - n_below])[
                [low_rank - n_below, high_rank - n_below]
            ]
    return np.partition(column, [low_rank, high_rank])[[low_rank, high_rank]]


def selected_median(values: NDArray) -> NDArray[np.float64]:
    """``np.median(values, axis=0)`` of finite columns (n_rows >= 1), as float64, shape (d,)."""
    n_rows = values.shape[0]
    low_rank, high_rank = (n_rows - 1) // 2, n_rows // 2
    out = np.empty(values.shape[1])
    for dim, column in columns(values):  # loop over dimensions only
        pair = _middle_statistics(np.ascontiguousarray(column), low_rank, high_rank)
        out[dim] = np.median(pair if high_rank > low_rank else pair[:1])
    return out
