"""``np.percentile`` of long columns near their ends, without partitioning whole columns.

A 0.5th percentile of a million steps needs the 5,000th and 5,001st smallest values only:
a strided sample bounds them, one comparison pass keeps the values below the bound (~1%),
and only those are partitioned. The two order statistics are then interpolated by
``np.quantile`` itself on a two-element array with the same interpolation weight, so the
result equals ``np.percentile(column, q)`` bit for bit (tests check it); a bound that keeps
too few values falls back to partitioning the whole column.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["selected_percentiles"]

_SAMPLE = 8192  # strided sample per column that places the bounds
_MARGIN = 64  # extra sample ranks past the target: the bound holds with a wide margin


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
    for dim in range(n_dims):  # loop over dimensions only
        column = np.ascontiguousarray(values[:, dim])
        for i in range(len(q)):  # each percentile's pair of neighbouring order statistics
            pair = _order_statistics(column, np.array([previous[i], following[i]]))
            out[i, dim] = np.quantile(pair, weight[i])
    return tuple(out)
