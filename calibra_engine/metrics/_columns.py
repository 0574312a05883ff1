"""Per-step columns read in cache-sized blocks, and what kernels scoring one batch share.

:class:`Column` hands out a column block by block (:mod:`calibra_engine.metrics._blocks`),
transposed and as float64; :func:`batch_shared` keeps small per-episode results with the
batch object (immutable; dropped with it) so the reference scales and the per-episode
kernels of one audit measure them once; the step speeds and moving-step quantiles go
into :func:`calibra_engine.metrics._segments.memo` under the keys other modules read.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import SchemaError
from calibra_engine.metrics._blocks import Block, episode_blocks, step_diff_rows, sum_of_squares
from calibra_engine.metrics._segments import memo, offsets_key, step_speed_key

__all__ = [
    "Column",
    "abs_third",
    "batch_shared",
    "moving_step_key",
    "remembered",
    "share_step_speed",
    "speed_key",
    "speed_rows",
    "stored_column",
]


def stored_column(batch: EpisodeBatch, column: str) -> NDArray:
    """The stored per-step column of ``batch`` (no copy)."""
    if column == "action":
        return batch.action
    if column == "state" and batch.state is not None:
        return batch.state
    if column in batch.extras:
        return batch.extras[column]
    found = ["action", *(["state"] if batch.state is not None else []), *batch.extras]
    raise SchemaError(f"expected a per-step column '{column}'; found {found}")


class Column:
    """One per-step column, read in cache-sized blocks of whole episodes.

    A block's values are a transposed float64 copy of its rows, (d, n_rows), with
    non-finite values as NaN (inf - inf would make NaN anyway; keep it uniform).
    """

    def __init__(self, batch: EpisodeBatch, column: str) -> None:
        stored = stored_column(batch, column)
        if stored.dtype not in (np.float32, np.float64):
            stored = stored.astype(np.float64)
        self.stored = stored
        shared = batch_shared(batch)
        if ("finite", column) not in shared:
            shared[("finite", column)] = bool(np.isfinite(stored).all())
            shared[("blocks", column)] = episode_blocks(batch.offsets, stored.shape[1])
        self.finite = shared[("finite", column)]
        self.blocks = shared[("blocks", column)]

    @property
    def n_dims(self) -> int:
        """Dimensions of the column."""
        return int(self.stored.shape[1])

    def third_counts(self, block: Block) -> NDArray[np.int64] | None:
        """(d, episodes) finite |Δ³x| per episode when known without looking: every value
        finite and float32 (no difference can overflow), so all but the first 3 steps."""
        if not (self.finite and self.stored.dtype == np.float32):
            return None
        per_episode = np.maximum(block.lengths - 3, 0)
        return np.broadcast_to(per_episode, (self.n_dims, per_episode.size))

    def values(self, block: Block) -> NDArray[np.float64]:
        """The block's rows transposed, (d, n_rows) float64; NaN where not finite."""
        values = np.array(self.stored[block.rows].T, dtype=np.float64, order="C")
        if not self.finite:
            values[~np.isfinite(values)] = np.nan
        return values


# Per-episode statistics shared by smoothness_scales and the kernels scoring the same batch
# (the audit measures the reference, then scores that batch): keyed by the batch object, which
# is immutable, and dropped with it. Only (n_episodes, d) arrays and block lists are kept.
_SHARED: weakref.WeakKeyDictionary[EpisodeBatch, dict[tuple, Any]] = weakref.WeakKeyDictionary()


def batch_shared(batch: EpisodeBatch) -> dict[tuple, Any]:
    """The dict of results shared by the kernels that measure ``batch``."""
    return _SHARED.setdefault(batch, {})


def abs_third(first: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """|Δ³x| from Δx (the step difference of the step difference of Δx), (d, n_rows)."""
    third = step_diff_rows(step_diff_rows(first, offsets), offsets)
    return np.abs(third, out=third)


def speed_rows(first: NDArray[np.float64], step: NDArray[np.float64]) -> NDArray[np.float64]:
    """‖Δx / step‖ per row of a (d, n_rows) block, (n_rows,)."""
    return np.sqrt(sum_of_squares(first / step[:, None]))


def speed_key(column: str, step: NDArray[np.float64]) -> tuple:
    """:func:`batch_shared` key of each episode's p95 ‖Δx / step‖ of ``column``."""
    return ("speed", column, np.asarray(step, np.float64).tobytes())


def share_step_speed(
    stored: NDArray, offsets: NDArray[np.int64], step: NDArray[np.float64], speed: NDArray
) -> None:
    """Remember ``speed`` as ``_segments.step_speed(stored, offsets, step)`` (same bits).

    Final speed and idle spans read that; the blocks computed it here already.
    """
    speed.flags.writeable = False
    memo(stored, step_speed_key(offsets, step), lambda: speed)


def moving_step_key(
    offsets: NDArray[np.int64], noise: NDArray[np.float64], quantile: float
) -> tuple:
    """``_segments.memo`` key of ``moving_step_quantile(column, offsets, noise, quantile)``.

    The reference scales sort the same moving steps; whoever measures this quantile of a
    read-only column first remembers it under this key and the other reads it.
    """
    noise = np.asarray(noise, np.float64).tobytes()
    return ("moving_step_quantile", offsets_key(offsets), noise, float(quantile))


class _NotRemembered(Exception):
    """Raised inside :func:`remembered`'s lookup: nothing is computed or stored."""


def _not_remembered() -> None:
    raise _NotRemembered


def remembered(stored: NDArray, key: tuple) -> Any:
    """What ``_segments.memo(stored, key, ...)`` holds, or None; never computes or stores."""
    try:
        return memo(stored, key, _not_remembered)
    except _NotRemembered:
        return None
