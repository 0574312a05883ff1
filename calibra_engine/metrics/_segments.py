"""Segment kernels: per-episode reductions and boundary-aware differences over flat columns."""

from __future__ import annotations

import weakref
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics._blocks import episode_blocks, step_diff_rows, sum_of_squares

__all__ = [
    "StepRanges",
    "boolean_runs",
    "column_reduce",
    "dtype_limit",
    "finite_or_nan",
    "memo",
    "rows_all",
    "rows_within",
    "segment_count",
    "segment_max",
    "segment_mean",
    "segment_median",
    "segment_sum",
    "step_diff",
    "step_episode",
    "step_speed",
    "step_speed_key",
    "transposed",
]

T = TypeVar("T")
MEMO_ENTRIES = 32  # results kept at once (a few per batch column; old batches drop out)
_MEMO: dict[tuple[int, Hashable], tuple[weakref.ref, object]] = {}


def memo(values: NDArray, key: Hashable, compute: Callable[[], T]) -> T:
    """``compute()``, remembered for as long as the read-only array ``values`` lives.

    For per-step arrays derived from a batch column (``batch.action`` is read-only) that
    several kernels need: the reference and the per-episode metrics measure the same batch,
    so each such array is computed once per audit. ``key`` names the result and everything
    else it depends on (offsets, scales: pass their bytes or a hash). A writeable ``values``
    is never remembered (its contents may change); neither is anything after ``values`` is
    freed. Arrays in the result should be treated as read-only (they are shared).
    """
    if values.flags.writeable:
        return compute()
    slot = (id(values), key)
    hit = _MEMO.get(slot)
    if hit is not None and hit[0]() is values:
        return hit[1]  # type: ignore[return-value]
    result = compute()
    if len(_MEMO) >= MEMO_ENTRIES:  # list(): one atomic copy, safe beside other threads
        for oldest in list(_MEMO)[:1]:
            _MEMO.pop(oldest, None)
    _MEMO[slot] = (weakref.ref(values, lambda _, slot=slot: _MEMO.pop(slot, None)), result)
    return result


def offsets_key(offsets: NDArray[np.int64]) -> int:
    """A hashable stand-in for ``offsets`` in a :func:`memo` key."""
    return hash(np.ascontiguousarray(offsets, dtype=np.int64).tobytes())


def finite_or_nan(values: NDArray) -> NDArray[np.float64]:
    """``values`` as a new float64 array, NaN where they are not finite (±inf, NaN)."""
    out = np.asarray(values).astype(np.float64)
    out[~np.isfinite(out)] = np.nan
    return out


def step_episode(offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Episode position of each step, shape (n_steps,)."""
    return np.repeat(np.arange(offsets.size - 1, dtype=np.int64), np.diff(offsets))


def step_diff(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Difference to the previous step; NaN on the first step of every episode.

    Parameters
    ----------
    values : ndarray of shape (n_steps,) or (n_steps, d)
    offsets : ndarray of shape (n_episodes + 1,)
    """
    out = np.empty(values.shape, dtype=np.float64)
    np.subtract(values[1:], values[:-1], out=out[1:], dtype=np.float64)  # one pass, no temp
    out[offsets[:-1]] = np.nan  # never difference across an episode boundary
    return out


_CUMSUM_CHUNK_ROWS = 1 << 16  # rows per subtraction: a few MB of temporaries whatever the data


def episode_cumsum(values: NDArray, offsets: NDArray[np.int64]) -> NDArray:
    """Running sum within each episode, computed in ``values`` (changed in place, returned).

    One cumulative sum over all rows, then each episode's total before its first step is
    subtracted, chunk by chunk of rows (no second copy of ``values``).

    Parameters
    ----------
    values : ndarray of shape (n_steps,) or (n_steps, d)
        Writable, of the dtype the sums are kept in.
    offsets : ndarray of shape (n_episodes + 1,)
    """
    np.cumsum(values, axis=0, out=values)
    starts = offsets[:-1]
    later = starts > 0
    before = np.zeros((starts.size, *values.shape[1:]), dtype=values.dtype)
    before[later] = values[starts[later] - 1]
    episode = step_episode(offsets)
    for start in range(0, values.shape[0], _CUMSUM_CHUNK_ROWS):  # chunks of rows, not episodes
        rows = slice(start, start + _CUMSUM_CHUNK_ROWS)
        values[rows] -= before[episode[rows]]
    return values


def step_speed(
    values: NDArray, offsets: NDArray[np.int64], step: NDArray[np.float64]
) -> NDArray[np.float64]:
    """‖Δx / step‖ per step, shape (n_steps,); NaN on first steps and non-finite rows.

    ``sqrt(sum((step_diff(values) / step) ** 2, axis=1))`` with non-finite values read as
    NaN, bit for bit; remembered per read-only ``values`` (:func:`memo`): final speed,
    idle spans and the smoothness speeds all use it. The result is read-only.
    """
    step = np.asarray(step, dtype=np.float64)
    return memo(values, step_speed_key(offsets, step), lambda: _step_speed(values, offsets, step))


def step_speed_key(offsets: NDArray[np.int64], step: NDArray[np.float64]) -> tuple:
    """:func:`memo` key of :func:`step_speed` (kernels that computed it store it under this)."""
    return ("step_speed", offsets_key(offsets), np.asarray(step, np.float64).tobytes())


NARROW_DIMS = 16  # up to this width, row sums of per-step values go column by column


def _step_speed(
    values: NDArray, offsets: NDArray[np.int64], step: NDArray[np.float64]
) -> NDArray[np.float64]:
    if not np.isfinite(values).all():
        values = finite_or_nan(values)
    n_steps, n_dims = values.shape
    if n_dims > NARROW_DIMS:  # wide rows: numpy's own row sums are fast enough
        with np.errstate(invalid="ignore", divide="ignore"):
            diff = step_diff(values, offsets)
            diff /= step
            diff *= diff
            speed = np.sqrt(np.sum(diff, axis=1))
        speed.flags.writeable = False
        return speed
    by_dim = transposed(values)  # (d, n): each dim's difference is one run
    speed = np.empty(n_steps)
    with np.errstate(invalid="ignore", divide="ignore"):
        for block in episode_blocks(offsets, n_dims):  # cache-sized runs of whole episodes
            first = step_diff_rows(by_dim[:, block.rows], block.offsets)
            speed[block.rows] = np.sqrt(sum_of_squares(first / step[:, None]))
    starts = offsets[:-1]
    speed[starts[starts < n_steps]] = np.nan  # also with no dimensions to difference
    speed.flags.writeable = False
    return speed


def transposed(values: NDArray) -> NDArray:
    """A C-contiguous (d, n) copy of a (n, d) array, copied in cache-sized row blocks.

    numpy's own transposing copy of a tall array walks memory with a d-element stride
    (~3x slower at d = 100 or 7); blocks of ~64k values stay in cache. Same dtype.
    """
    values = np.asarray(values)
    out = np.empty(values.shape[::-1], dtype=values.dtype)
    rows = max(64, 65_536 // max(values.shape[1], 1))
    for start in range(0, values.shape[0], rows):
        out[:, start : start + rows] = values[start : start + rows].T
    return out


def column_reduce(ufunc: np.ufunc, values: NDArray) -> NDArray:
    """``ufunc.reduce(values, axis=0)`` for an order-free ufunc (max, min, fmax, fmin, and, or).

    A reduction down the rows of a narrow (n_steps, d) array runs d-wide inner loops;
    folding k rows into one (n / k, k * d) row first gives long vectorized loops (~15x faster
    at d = 7). The result is the same for any ufunc whose result does not depend on the
    order (not ``add``: float sums would round differently).
    """
    values = np.asarray(values)
    if values.ndim != 2 or values.shape[0] < 2 or values.shape[1] == 0:
        return ufunc.reduce(values, axis=0)
    n_steps, n_dims = values.shape
    fold = max(1, min(n_steps, 1024 // n_dims))
    whole = (n_steps // fold) * fold
    head = ufunc.reduce(values[:whole].reshape(whole // fold, fold * n_dims), axis=0)
    out = ufunc.reduce(head.reshape(fold, n_dims), axis=0)
    if whole < n_steps:
        out = ufunc(out, ufunc.reduce(values[whole:], axis=0))
    return out


def dtype_limit(limit: NDArray[np.float64], dtype: np.dtype) -> NDArray:
    """The largest ``dtype`` value <= each ``limit``: ``x <= it`` iff ``x <= limit`` for x of ``dtype``.

    Lets a float32 column be compared with a float64 threshold in float32 (no float64
    copy), exactly. Non-float dtypes and float64 get ``limit`` back unchanged.
    """
    limit = np.asarray(limit, dtype=np.float64)
    if np.dtype(dtype) != np.float32:
        return limit
    with np.errstate(over="ignore", invalid="ignore"):
        rounded = limit.astype(np.float32)
        over = rounded.astype(np.float64) > limit
    rounded[over] = np.nextafter(rounded[over], np.float32(-np.inf))
    return rounded


def rows_within(
    values: NDArray, limit: NDArray[np.float64], *, steps: bool = False
) -> NDArray[np.bool_]:
    """Rows where every ``|values[t, j]| <= limit[j]`` (``steps``: ``|values[t] - values[t-1]|``).

    Exactly ``(np.abs(values) <= limit).all(axis=1)`` (``steps``: of ``np.diff(values,
    axis=0)`` in the column's dtype, row 0 False), NaN never within, but dimension by
    dimension on the rows still in the running: the first finite limit usually leaves few
    (a zeroed or frozen step is rare), so the rest costs little.
    """
    n_steps = values.shape[0]
    out = np.zeros(n_steps, dtype=bool)
    if n_steps <= int(steps):
        return out
    near = dtype_limit(limit, values.dtype)
    rows = None
    with np.errstate(invalid="ignore", over="ignore"):
        for j in np.argsort(np.isinf(near), kind="stable"):  # finite limits filter first
            column = values[:, j]
            if rows is None:
                x = column[1:] - column[:-1] if steps else column
                rows = np.flatnonzero(np.abs(x) <= near[j]) + int(steps)
            else:
                x = column[rows] - column[rows - 1] if steps else column[rows]
                rows = rows[np.abs(x) <= near[j]]
            if rows.size == 0:
                return out
    if rows is None:  # no dimensions: every row is within
        out[int(steps) :] = True
        return out
    out[rows] = True
    return out


def rows_all(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``mask.all(axis=1)`` for (n_steps, d), column by column when d is small (faster)."""
    if mask.ndim != 2 or not 0 < mask.shape[1] <= NARROW_DIMS:
        return mask.all(axis=1)
    out = mask[:, 0].copy()
    for j in range(1, mask.shape[1]):
        out &= mask[:, j]
    return out


def segment_sum(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode sum ignoring NaN; shape (n_episodes,) or (n_episodes, d)."""
    clean = np.where(np.isnan(values), 0.0, values).astype(np.float64, copy=False)
    return np.add.reduceat(clean, offsets[:-1], axis=0)


def segment_count(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Per-episode count of True steps."""
    return np.add.reduceat(mask.astype(np.int64), offsets[:-1], axis=0)


def segment_mean(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode mean over non-NaN steps; NaN where an episode has none."""
    valid = ~np.isnan(values)
    n_valid = segment_count(valid, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n_valid > 0, segment_sum(values, offsets) / np.maximum(n_valid, 1), np.nan)


def segment_max(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode max over non-NaN steps; NaN where an episode has none."""
    out = np.fmax.reduceat(values, offsets[:-1], axis=0).astype(np.float64, copy=False)
    out[np.isneginf(out)] = np.nan  # as before: -inf steps count as missing
    return out


def segment_median(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode median of a 1-D per-step column, ignoring NaN (one global sort)."""
    episode = step_episode(offsets)
    valid = ~np.isnan(values)
    episode, values = episode[valid], values[valid]
    n_episodes = offsets.size - 1
    out = np.full(n_episodes, np.nan)
    if values.size == 0:
        return out
    order = np.lexsort((values, episode))
    sorted_values = values[order]
    counts = np.bincount(episode, minlength=n_episodes)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts > 0
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    out[has] = 0.5 * (sorted_values[lo[has]] + sorted_values[hi[has]])
    return out


@dataclass(frozen=True)
class StepRanges:
    """Columnar list of step ranges (e.g. a frozen block), each inside one episode.

    Attributes
    ----------
    episode_position : ndarray of shape (k,), int64
    start_step : ndarray of shape (k,), int64
        First step of the range, counted within the episode.
    stop_step : ndarray of shape (k,), int64
        One past the last step (exclusive).
    """

    episode_position: NDArray[np.int64]
    start_step: NDArray[np.int64]
    stop_step: NDArray[np.int64]

    @property
    def n_steps(self) -> NDArray[np.int64]:
        """Length of each range in steps."""
        return self.stop_step - self.start_step

    def where(self, keep: NDArray[np.bool_]) -> StepRanges:
        """The ranges where ``keep`` is True."""
        return StepRanges(self.episode_position[keep], self.start_step[keep], self.stop_step[keep])

    @staticmethod
    def empty() -> StepRanges:
        """No ranges."""
        none = np.zeros(0, dtype=np.int64)
        return StepRanges(none, none.copy(), none.copy())


def boolean_runs(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> StepRanges:
    """Maximal runs of True steps, split at episode boundaries.

    Parameters
    ----------
    mask : ndarray of shape (n_steps,), bool
    offsets : ndarray of shape (n_episodes + 1,)
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.size == 0:
        return StepRanges.empty()
    starts_mask = mask.copy()
    starts_mask[1:] &= ~mask[:-1]
    starts_mask[offsets[:-1]] = mask[offsets[:-1]]  # a run never continues across a boundary
    ends_mask = mask.copy()
    ends_mask[:-1] &= ~mask[1:]
    last_rows = offsets[1:] - 1
    ends_mask[last_rows] = mask[last_rows]
    start_rows = np.flatnonzero(starts_mask)
    stop_rows = np.flatnonzero(ends_mask) + 1
    episode = np.searchsorted(offsets, start_rows, side="right") - 1
    base = offsets[episode]
    return StepRanges(episode.astype(np.int64), start_rows - base, stop_rows - base)
