"""Per-episode order statistics: every episode's quantiles in a few vectorized sorts.

Episodes are grouped into length buckets (longest <= ``PAD_RATIO`` x shortest) and each
bucket is sorted as one (n_group, width, d) block along the step axis, rows padded with NaN
(sorted last): n log(L) work, no Python loop per episode, one sort serving every quantile
asked of the same values. Per-episode extents (max, min, count) live here too: wide columns
reduce over the same length buckets.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics._segments import (
    finite_or_nan,
    memo,
    offsets_key,
    segment_count,
    segment_max,
)

__all__ = ["PAD_RATIO", "episode_quantile", "moving_step_quantile", "segment_extent"]

Quantiles = float | tuple[float, ...]
Result = NDArray[np.float64] | tuple[NDArray[np.float64], ...]


def episode_quantile(
    values: NDArray, offsets: NDArray[np.int64], quantile: float | tuple[float, ...]
) -> NDArray[np.float64] | tuple[NDArray[np.float64], ...]:
    """Per-episode, per-dim quantile(s) ignoring non-finite values (lower order statistic).

    Episodes are grouped into length buckets (longest <= ``PAD_RATIO`` x shortest) and each
    bucket is sorted as one (n_group, width, d) block along the step axis, rows padded with
    NaN (sorted last): n log(L) work, no Python loop per episode, one sort serving every
    quantile asked. The q-quantile of a row with ``c`` finite values is its
    ``floor(q (c - 1))``-th smallest, exactly (one of the episode's own values, as float64);
    NaN when c = 0. It depends on the episode's values alone: not on its position, the
    other episodes or the column's extremes, so an episode scored alone, in a chunk or in
    the whole dataset gets the same bits.

    Parameters
    ----------
    values : ndarray of shape (n_steps, d) or (n_steps,)
    offsets : ndarray of shape (n_episodes + 1,)
    quantile : float in [0, 1], or a tuple of them

    Returns
    -------
    ndarray of shape (n_episodes, d), or a tuple of them (one per quantile)
    """
    values = np.asarray(values)
    values = values.reshape(values.shape[0], -1)

    def block(group: NDArray[np.int64], width: int) -> NDArray:
        return _gathered(values, offsets, group, width)

    return _bucket_quantiles(offsets, values.shape[1], quantile, block, 0)


def moving_step_quantile(
    values: NDArray,
    offsets: NDArray[np.int64],
    noise: NDArray[np.float64],
    quantile: Quantiles,
    *,
    episodes: NDArray[np.int64] | None = None,
) -> Result:
    """``episode_quantile(moving_steps(values, offsets, noise), offsets, quantile)``, bit for bit.

    The moving step sizes |x_t - x_(t-1)| (float64; within ``noise`` counts as not moving)
    are formed bucket by bucket from the gathered values, never as a whole (n_steps, d)
    float64 array.

    Parameters
    ----------
    values : ndarray of shape (n_steps, d)
    offsets : ndarray of shape (n_episodes + 1,)
    noise : ndarray of shape (d,)
    quantile : float in [0, 1], or a tuple of them
    episodes : ndarray of int64 or None, default=None
        Only these episode positions (sorted, unique; the others' rows are NaN), as if the
        batch held only them: the rows equal those of ``batch.select(episodes)``.
    """
    values = np.asarray(values)
    values = values.reshape(values.shape[0], -1)

    def block(group: NDArray[np.int64], width: int) -> NDArray:
        gathered = _gathered(values, offsets, group, width + 1, pad=False)
        steps = np.subtract(gathered[:, 1:], gathered[:, :-1], dtype=np.float64)
        np.abs(steps, out=steps)
        np.copyto(steps, np.nan, where=steps <= noise)  # still (NaN stays NaN)
        stop = (offsets[1:] - offsets[:-1])[group] - 1  # steps per episode
        past = np.arange(width)[None, :] >= stop[:, None]
        if past.any():
            steps[past] = np.nan
        return steps

    return _bucket_quantiles(offsets, values.shape[1], quantile, block, 1, episodes)


def _bucket_quantiles(
    offsets: NDArray[np.int64],
    n_dims: int,
    quantile: Quantiles,
    make_block: Callable[[NDArray[np.int64], int], NDArray],
    shrink: int,
    episodes: NDArray[np.int64] | None = None,
) -> Result:
    """Sort each length bucket's ``make_block(group, width - shrink)`` and pick the quantiles."""
    n_episodes = offsets.size - 1
    quantiles = quantile if isinstance(quantile, tuple) else (quantile,)
    picked = [np.full((n_episodes, n_dims), np.nan) for _ in quantiles]
    with np.errstate(all="ignore"):
        for group in _blocks(_length_buckets(np.diff(offsets), episodes), offsets, n_dims):
            width = int(offsets[group[-1] + 1] - offsets[group[-1]]) - shrink
            if width <= 0:
                continue
            block = _Sorted(make_block(group, width))
            start, stop = block.finite_bounds()  # a row: -inf, finite | +inf, NaN
            counts = stop - start  # finite values per (episode, dim), (n_group, d)
            has = counts > 0
            for q, out in zip(quantiles, picked, strict=True):
                out[group] = block.at(start + np.floor(q * (counts - 1)).astype(np.int64), has)
    return tuple(picked) if isinstance(quantile, tuple) else picked[0]


PAD_RATIO = 1.25  # a length bucket pads its episodes by at most 25% (NaN, sorted last)
BLOCK_VALUES = 1 << 20  # values per sorted block (8 MB of float64): cache-sized, not O(n_steps)


def _blocks(
    buckets: list[NDArray[np.int64]], offsets: NDArray[np.int64], n_dims: int
) -> list[NDArray[np.int64]]:
    """The buckets cut into runs of episodes whose padded block holds <= BLOCK_VALUES values.

    Every episode's order statistics are those of its own row, so cutting changes no value;
    it bounds the temporaries (a 200 x 1,000 x 100-D column was one 160 MB block).
    """
    lengths = np.diff(offsets)
    out = []
    for bucket in buckets:
        per_episode = max(1, int(lengths[bucket[-1]]) * n_dims)
        size = max(1, BLOCK_VALUES // per_episode)
        out.extend(bucket[start : start + size] for start in range(0, bucket.size, size))
    return out


def _length_buckets(
    lengths: NDArray[np.int64], episodes: NDArray[np.int64] | None = None
) -> list[NDArray[np.int64]]:
    """Episode positions grouped so each group's longest is <= PAD_RATIO x its shortest.

    Greedy from the shortest episode: O(log(L_max / L_min)) groups, whatever the lengths.
    Empty episodes are in no group (their quantile is NaN); so are episodes not in
    ``episodes`` when it is given.
    """
    order = np.argsort(lengths, kind="stable")
    if episodes is not None:
        order = order[np.isin(order, episodes)]
    order = order[lengths[order] > 0]
    sorted_lengths = lengths[order]
    groups, i = [], 0
    while i < order.size:
        cap = max(sorted_lengths[i] * PAD_RATIO, sorted_lengths[i] + 4)
        j = int(np.searchsorted(sorted_lengths, cap, side="right"))
        groups.append(order[i:j])
        i = j
    return groups


def _gathered(
    values: NDArray,
    offsets: NDArray[np.int64],
    group: NDArray[np.int64],
    width: int,
    *,
    pad: bool = True,
) -> NDArray:
    """The group's steps as a new (n_group, width, d) array (float32 stays float32).

    With ``pad``, steps past an episode's end are NaN (a sorted row then reads -inf,
    finite values, +inf, NaN); without, they repeat the column's last row.
    """
    dtype = values.dtype if values.dtype in (np.float32, np.float64) else np.float64
    n_steps = values.shape[0]
    first, last = int(group[0]), int(group[-1])
    consecutive = last - first + 1 == group.size  # stored back to back: a slice, no gather
    if consecutive and (np.diff(offsets[first : last + 2]) == width).all():  # one length
        whole = values[offsets[first] : offsets[last + 1]].reshape(group.size, width, -1)
        return np.array(whole, dtype=dtype) if pad else np.asarray(whole, dtype=dtype)
    rows = offsets[:-1][group][:, None] + np.arange(width)[None, :]
    block = np.take(values, np.minimum(rows, n_steps - 1), axis=0).astype(dtype, copy=False)
    if pad:
        block[rows >= offsets[1:][group][:, None]] = np.nan
    return block


SHORT_ROWS = 32  # rows this short are counted in one pass; longer ones bisected


class _Sorted:
    """A (n_group, width, d) block sorted along axis 1, read at per-(row, dim) steps."""

    def __init__(self, block: NDArray) -> None:
        block.sort(axis=1)
        self.block = block
        n_rows, self.width, n_dims = block.shape
        self.base = np.arange(n_rows)[:, None] * (self.width * n_dims) + np.arange(n_dims)
        self.n_dims = n_dims

    def at(self, step: NDArray[np.int64], keep: NDArray[np.bool_] | None) -> NDArray:
        """block[i, step[i, j], j] as float64, (n_group, d); NaN where not ``keep``."""
        flat = self.base + np.clip(step, 0, self.width - 1) * self.n_dims
        value = self.block.reshape(-1)[flat].astype(np.float64)
        return value if keep is None else np.where(keep, value, np.nan)

    def finite_bounds(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Per (row, dim): the number of -inf values, and of values below +inf."""
        return self._prefix(lambda v: v == -np.inf), self._prefix(lambda v: v < np.inf)

    def _prefix(self, holds: Callable[[NDArray], NDArray[np.bool_]]) -> NDArray[np.int64]:
        """How many leading steps of each sorted row satisfy ``holds`` (true on a prefix)."""
        first, last = self.block[:, 0], self.block[:, -1]
        lo = np.zeros(first.shape, np.int64)
        hi = np.full_like(lo, self.width)
        with np.errstate(invalid="ignore"):
            if not holds(first).any():
                return lo
            if holds(last).all():
                return hi
            if self.width <= SHORT_ROWS:  # one pass, 8-bit counts
                inside = holds(self.block).view(np.uint8)
                return np.add.reduce(inside, axis=1, dtype=np.uint8).astype(np.int64)
            while (lo < hi).any():  # bisection: O(log width) reads per row
                mid = (lo + hi) // 2
                inside = holds(self.at(mid, None)) & (mid < hi)
                lo = np.where(inside, mid + 1, lo)
                hi = np.where(inside | (mid >= hi), hi, mid)
        return lo


def segment_extent(
    values: NDArray, offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Per-episode max, min and count of the finite values of a (n_steps, d) column.

    Each (n_episodes, d); max and min are NaN where an episode has no finite value.
    Remembered per read-only ``values`` (:func:`memo`): dead dimensions, the reference's
    episode ranges and the per-episode dead-dimension check all read it. Read-only result.
    """
    return memo(values, ("extent", offsets_key(offsets)), lambda: _extent(values, offsets))


def _extent(
    values: NDArray, offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    starts = offsets[:-1]
    if np.isfinite(values).all():  # max/min in the column's own dtype: exact either way
        if values.ndim == 2 and values.shape[1] >= WIDE_DIMS:
            high, low = _wide_extent(values, offsets)
        else:
            high = np.maximum.reduceat(values, starts, axis=0).astype(np.float64)
            low = np.minimum.reduceat(values, starts, axis=0).astype(np.float64)
        count = np.broadcast_to(np.diff(offsets)[:, None], high.shape).copy()
    else:
        clean = finite_or_nan(values)
        count = segment_count(~np.isnan(clean), offsets)
        high = segment_max(clean, offsets)
        low = -segment_max(-clean, offsets)
    for array in (high, low, count):
        array.flags.writeable = False
    return high, low, count


WIDE_DIMS = 32  # from this width, per-episode max/min run on (episodes, steps, d) blocks


def _wide_extent(
    values: NDArray, offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-episode max and min of a wide finite column, one length bucket at a time.

    ``reduceat`` down the rows of a wide column is ~15x slower than a reduction over the
    step axis of a (n_group, width, d) block; shorter episodes are padded with their own
    last step, which changes neither max nor min.
    """
    n_episodes, n_dims = offsets.size - 1, values.shape[1]
    high = np.full((n_episodes, n_dims), np.nan)
    low = np.full((n_episodes, n_dims), np.nan)
    for group in _length_buckets(np.diff(offsets)):
        width = int((offsets[1:] - offsets[:-1])[group].max())
        rows = offsets[:-1][group][:, None] + np.arange(width)[None, :]
        block = np.take(values, np.minimum(rows, offsets[1:][group][:, None] - 1), axis=0)
        high[group] = block.max(axis=1)
        low[group] = block.min(axis=1)
    return high, low
