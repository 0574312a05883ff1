"""Cache-sized blocks of whole episodes and exact per-episode order statistics over them.

A per-step kernel that streams a 1M x 7 float64 column through ten numpy passes is bound by
memory bandwidth; run over blocks of whole episodes of ~1 MiB, its temporaries stay in
cache and each pass costs about a third. Within a block a column is held transposed,
(d, n_rows), so every pass over a dimension and every reduction over dimensions runs over
contiguous memory. Every value is computed exactly as on the whole (n_steps, d) column: a
step difference never crosses an episode start, a block never splits one, and sums over
dimensions add in numpy's order.

:func:`block_order_stats` with :func:`finish_quantile` equals
:func:`calibra_engine.metrics.scales.episode_quantile` bit for bit: both pick an episode's
own value, so neither depends on the block, the batch or the column's extremes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BLOCK_ELEMENTS",
    "Block",
    "OrderStats",
    "block_order_stats",
    "episode_blocks",
    "finish_quantile",
    "pair_order_stats",
    "step_diff_rows",
    "sum_of_squares",
]

BLOCK_ELEMENTS = 1 << 17  # values per block (1 MiB of float64): the temporaries fit in cache
MAX_PAD_RATIO = 2  # a block's padded (episodes x longest) layout is at most twice its steps
SMALL_DIMS = 8  # below this numpy sums a row's terms one after the other (pairwise above)
PAIRWISE_BLOCK = 128  # numpy's pairwise sum splits a row of more terms in halves


@dataclass(frozen=True)
class Block:
    """A run of whole episodes: global ``rows`` and ``episodes``, block-local ``offsets``.

    ``width`` is the longest episode of the block (its padded layout's row length);
    ``gather`` (episodes, width) is the block row of each padded slot, 0 (the block's first
    step) past an episode's end, or None when every episode is ``width`` long.
    """

    rows: slice
    episodes: slice
    offsets: NDArray[np.int64]
    lengths: NDArray[np.int64]
    width: int
    gather: NDArray[np.int64] | None = None


def episode_blocks(offsets: NDArray[np.int64], n_dims: int) -> list[Block]:
    """Split episodes into consecutive runs of about ``BLOCK_ELEMENTS`` values.

    A run ends before the episode that would take it past ``BLOCK_ELEMENTS`` values or make
    its padded layout more than ``MAX_PAD_RATIO`` times its steps; an episode larger than a
    block is a block of its own. Costs O(n_episodes) numpy work, one Python step per block.
    """
    lengths = np.diff(offsets)
    n_episodes = lengths.size
    max_rows = max(BLOCK_ELEMENTS // max(n_dims, 1), 1)
    blocks = []
    start = 0
    while start < n_episodes:
        # a run never holds more steps than a block: look no further than that
        reach = int(np.searchsorted(offsets, offsets[start] + max_rows, side="right")) - 1
        window = lengths[start : max(reach, start + 1)]
        count = np.arange(1, window.size + 1)
        padded = count * np.maximum.accumulate(window)
        ok = (padded <= max_rows) & (padded <= MAX_PAD_RATIO * np.cumsum(window))
        n_taken = window.size if ok.all() else max(int(np.argmin(ok)), 1)
        stop = start + n_taken
        block_lengths = lengths[start:stop]
        local = offsets[start : stop + 1] - offsets[start]
        width = int(block_lengths.max())
        gather = None
        if (block_lengths != width).any():
            step = np.arange(width)[None, :]
            inside = step < block_lengths[:, None]
            gather = np.where(inside, local[:-1, None] + step, 0)
        blocks.append(
            Block(
                rows=slice(int(offsets[start]), int(offsets[stop])),
                episodes=slice(start, stop),
                offsets=local,
                lengths=block_lengths,
                width=width,
                gather=gather,
            )
        )
        start = stop
    return blocks


@dataclass
class OrderStats:
    """Per-episode order statistics of one column, gathered block by block.

    ``values[q]`` (n_episodes, d) holds each episode's lower order statistic at quantile q
    of its finite values, ``counts`` (n_episodes, d) how many finite values it has.
    """

    values: dict[float, NDArray[np.float64]]
    counts: NDArray[np.int64]

    @staticmethod
    def empty(n_episodes: int, n_dims: int, quantiles: tuple[float, ...]) -> OrderStats:
        """Nothing gathered yet."""
        return OrderStats(
            values={q: np.full((n_episodes, n_dims), np.nan) for q in quantiles},
            counts=np.zeros((n_episodes, n_dims), np.int64),
        )


def block_order_stats(
    values: NDArray[np.float64],
    block: Block,
    out: OrderStats,
    counts: NDArray[np.int64] | None = None,
) -> None:
    """Add the order statistics of ``values`` (the block's rows, (d, n_rows)) to ``out``.

    Non-finite values are missing. One sort of the padded (d, episodes, width) layout, NaN
    last; every quantile is read from it. The padding is gathered from
    the block's first step when that is NaN (a step difference's first step always is). ``counts`` (d, episodes), when
    the caller knows them, are the finite values per row; ``values`` then holds no ±inf.
    """
    n_dims, n_rows = values.shape
    n_block = block.lengths.size
    if _one_pick(values, block, out, counts):
        return
    if block.width * n_block == n_rows:  # equal lengths: no padding
        pad = values.reshape(n_dims, n_block, block.width).copy()
    elif np.isnan(values[:, 0]).all():  # slots past an episode's end read this NaN step
        pad = np.take(values, block.gather, axis=1)
    else:
        pad = np.full((n_dims, n_block, block.width), np.nan)
        slot = np.repeat(np.arange(n_block) * block.width - block.offsets[:-1], block.lengths)
        pad.reshape(n_dims, -1)[:, slot + np.arange(n_rows)] = values
    if counts is None:
        finite = np.isfinite(pad)
        counts = _row_counts(finite)  # (d, n_block)
        if not finite.all():
            pad[~finite] = np.nan
    pad.sort(axis=2)
    out.counts[block.episodes] = counts.T
    # flat index of (dim, episode, pick) into the sorted pad; a pick of an empty row is
    # clipped to its first slot and masked by its count
    flat = pad.reshape(-1)
    base = np.arange(n_dims * n_block).reshape(n_dims, n_block) * block.width
    for q, chosen in out.values.items():
        pick = np.floor(q * (counts - 1)).astype(np.int64)
        np.maximum(pick, 0, out=pick)
        chosen[block.episodes] = flat[base + pick].T


def _one_pick(
    values: NDArray[np.float64],
    block: Block,
    out: OrderStats,
    counts: NDArray[np.int64] | None,
) -> bool:
    """:func:`block_order_stats` by one partition where one rank serves every row.

    When the caller knows the counts, they are equal and positive in every row, and the
    block has one quantile and no padding (equal episode lengths), that rank's value is
    the same with ``np.partition`` (NaN last, like sort) as with a sort, at about half the
    cost. False (nothing done) otherwise.
    """
    n_dims, n_rows = values.shape
    n_block = block.lengths.size
    if counts is None or len(out.values) != 1 or block.width * n_block != n_rows:
        return False
    count = int(counts.flat[0]) if counts.size else 0
    if count <= 0 or not (counts == count).all():
        return False
    ((q, chosen),) = out.values.items()
    pick = max(int(np.floor(q * (count - 1))), 0)
    pad = values.reshape(n_dims, n_block, block.width).copy()
    pad.partition(pick, axis=2)
    out.counts[block.episodes] = counts.T
    chosen[block.episodes] = pad[:, :, pick].T
    return True


def pair_order_stats(
    values: NDArray[np.float64],
    block: Block,
    episodes: NDArray[np.int64],
    dims: NDArray[np.int64],
    out: OrderStats,
) -> None:
    """:func:`block_order_stats` of ``values`` read only at (block episode, dim) pairs.

    Counts and quantiles are set only for the unique pairs ``(episodes[i], dims[i])``
    (block-local episodes): the others stay as they were. For a caller that reads the
    quantiles of a few rows, at the cost of one sort of those rows instead of the whole block.
    """
    pairs = np.unique(dims.astype(np.int64) * block.lengths.size + episodes)
    dim, episode = np.divmod(pairs, block.lengths.size)
    step = np.arange(block.width)[None, :]
    inside = step < block.lengths[episode][:, None]
    flat = dim[:, None] * values.shape[1] + block.offsets[episode][:, None] + step
    rows = np.where(inside, values.reshape(-1)[np.where(inside, flat, 0)], np.nan)
    ok = np.isfinite(rows)
    counts = ok.sum(axis=1)
    rows[~ok] = np.nan
    rows.sort(axis=1)
    where = block.episodes.start + episode
    out.counts[where, dim] = counts
    for q, chosen in out.values.items():
        pick = np.maximum(np.floor(q * (counts - 1)).astype(np.int64), 0)
        chosen[where, dim] = rows[np.arange(pairs.size), pick]


def _row_counts(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """True values along the last axis of a (d, episodes, width) mask, (d, episodes).

    A matrix-vector product: exact (counts < 2**24 in float32) and, for short rows, ~5x
    faster than a sum over the short axis.
    """
    width = mask.shape[-1]
    ones = np.ones(width, dtype=np.float32)
    counts = mask.reshape(-1, width).astype(np.float32) @ ones
    return counts.astype(np.int64).reshape(mask.shape[:-1])


def finish_quantile(stats: OrderStats, quantile: float) -> NDArray[np.float64]:
    """``episode_quantile`` of the gathered column at ``quantile``, bit for bit, (N, d)."""
    return np.where(stats.counts > 0, stats.values[quantile], np.nan)


def step_diff_rows(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """``_segments.step_diff`` of a column held as (d, n_rows): NaN on each segment's first step."""
    out = np.empty(values.shape, dtype=np.float64)
    np.subtract(values[:, 1:], values[:, :-1], out=out[:, 1:], dtype=np.float64)
    out[:, offsets[:-1]] = np.nan  # never difference across an episode boundary
    return out


def sum_of_squares(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Σ_d values[d]² per row of a (d, n_rows) block, as ``np.sum(x**2, axis=1)`` of (n_rows, d).

    Bit for bit: numpy sums a row's d terms pairwise (``pairwise_sum``: one after the other
    below 8 terms; up to ``PAIRWISE_BLOCK`` terms in 8 running sums combined as a tree, the
    rest added after), so whole rows are added in that order. Above ``PAIRWISE_BLOCK``
    terms (numpy then splits the row in halves) the squares go back to (n_rows, d).
    """
    n_dims = values.shape[0]
    if n_dims == 0 or n_dims > PAIRWISE_BLOCK:
        return np.sum(np.ascontiguousarray((values**2).T), axis=1)
    squares = values**2
    if n_dims < SMALL_DIMS:
        total = squares[0].copy()
        for dim in range(1, n_dims):
            total += squares[dim]
        return total
    partial = squares[:SMALL_DIMS].copy()  # numpy's r[0..7]
    stop = n_dims - n_dims % SMALL_DIMS
    for first in range(SMALL_DIMS, stop, SMALL_DIMS):
        partial += squares[first : first + SMALL_DIMS]
    r = partial
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for dim in range(stop, n_dims):
        total += squares[dim]
    return total
