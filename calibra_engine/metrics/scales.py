"""Dataset-level robust scales that make per-episode metrics unit-free and length-unbiased.

Rules (reasons and references in docs/metrics.md, "Scales"):

- **Noise floor.** A change of at most ``NOISE_ULPS`` float32 ULPs at a dimension's largest
  magnitude is rounding, never motion (float32 stores ~7 significant digits; a float64
  pipeline saved as float32, or a constant joint read back, flickers by one ULP).
- **Resolution.** A dimension's quantum is the median over episodes of each episode's
  ``RESOLUTION_QUANTILE`` quantile of its non-noise step sizes: for quantized data (servo ticks, 0.1° commands) every step is a
  multiple of the quantum, so the low quantile *is* the quantum; for continuous data it is
  a small real step. Scales a detector divides by are floored by it.
- **Bounded influence.** Step, jerk and speed scales are medians over *per-episode*
  statistics, so one episode (however long or faulty) moves them by at most one rank:
  faulting, adding or removing a few episodes cannot move the verdict of the others.
- **Static dimensions.** A dimension that never changes beyond the noise floor anywhere is
  *static*: its step scale is +inf, so it contributes nothing to any step-unit metric (jerk,
  velocity, idle speed, frozen repeats), and it is reported once at dataset level.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._segments import column_reduce, step_diff

__all__ = [
    "DEAD_MIN_RANGE_QUANTA",
    "NOISE_ULPS",
    "RANGE_FLOOR_QUANTA",
    "RESOLUTION_QUANTILE",
    "DatasetScales",
    "dataset_scales",
    "episode_quantile",
    "moving_steps",
    "nan_median_rows",
    "noise_floor",
    "nominal_dt_s",
    "quantile_sample",
]

NOISE_ULPS = 4.0  # changes up to 4 float32 ULPs at the dimension's magnitude are rounding
RESOLUTION_QUANTILE = 0.05  # low quantile of moving step sizes = the quantum of quantized data
RANGE_FLOOR_QUANTA = 10.0  # a range scale spans at least 10 quanta (one tick is <= 10% of it)
DEAD_MIN_RANGE_QUANTA = 5.0  # a dim typically moving < 5 quanta per episode is never "dead"


@dataclass(frozen=True)
class DatasetScales:
    """Robust per-dimension scales measured once over a whole dataset.

    Per-episode metrics divide by these instead of by the episode's own statistics, so
    an episode's score does not depend on how long it is, and raw servo ticks and radians
    become comparable. Watch mode passes the scales of the dataset so far.

    Attributes
    ----------
    nominal_dt_s : float
        1 / fps_hz when declared, else the median step interval.
    action_step : ndarray of shape (n_action_dims,)
        Median over episodes of each episode's median moving |a_t - a_{t-1}| (moving: above
        ``action_noise``), floored by ``action_resolution``; +inf for a static dimension.
    action_range : ndarray of shape (n_action_dims,)
        Interquartile range of each action dimension (full range when that is 0), floored
        by ``RANGE_FLOOR_QUANTA`` quanta; max(|median|, 1) for a static dimension.
    action_resolution : ndarray of shape (n_action_dims,)
        Quantum of each dimension: median over episodes of the 5th percentile of its moving
        step sizes (see module docstring); NaN for a static dimension.
    action_noise : ndarray of shape (n_action_dims,)
        Largest change that is float32 rounding (``NOISE_ULPS`` ULPs at the max magnitude).
    action_static : ndarray of shape (n_action_dims,), bool
        Never changes beyond ``action_noise`` in the dataset.
    state_step, state_range, state_resolution, state_noise, state_static : or None
        The same for ``state``.
    """

    nominal_dt_s: float
    action_step: NDArray[np.float64]
    action_range: NDArray[np.float64]
    state_step: NDArray[np.float64] | None = None
    state_range: NDArray[np.float64] | None = None
    action_resolution: NDArray[np.float64] | None = None
    action_noise: NDArray[np.float64] | None = None
    action_static: NDArray[np.bool_] | None = None
    state_resolution: NDArray[np.float64] | None = None
    state_noise: NDArray[np.float64] | None = None
    state_static: NDArray[np.bool_] | None = None

    def noise(self, column: str, n_dims: int) -> NDArray[np.float64]:
        """Noise floor of ``column`` (zeros for a column these scales do not cover)."""
        found = {"action": self.action_noise, "state": self.state_noise}.get(column)
        return np.zeros(n_dims) if found is None else found

    def resolution(self, column: str, n_dims: int) -> NDArray[np.float64]:
        """Quantum of ``column`` with static dims as 0 (zeros when not covered)."""
        found = {"action": self.action_resolution, "state": self.state_resolution}.get(column)
        return np.zeros(n_dims) if found is None else np.nan_to_num(found, nan=0.0)

    def static(self, column: str, n_dims: int) -> NDArray[np.bool_]:
        """Static dims of ``column`` (none when not covered)."""
        found = {"action": self.action_static, "state": self.state_static}.get(column)
        return np.zeros(n_dims, bool) if found is None else found


MAX_QUANTILE_SAMPLES = 250_000


def quantile_sample(values: NDArray) -> NDArray:
    """Every k-th value, so at most ~MAX_QUANTILE_SAMPLES remain.

    Dataset-level robust scales are medians and percentiles over millions of steps; a
    deterministic stride sample of 250k gives the same value to well under 1% at a
    fraction of the cost of partitioning everything.
    """
    stride = max(1, -(-values.shape[0] // MAX_QUANTILE_SAMPLES))
    return values[::stride]


def episode_quantile(
    values: NDArray, offsets: NDArray[np.int64], quantile: float | tuple[float, ...]
) -> NDArray[np.float64] | tuple[NDArray[np.float64], ...]:
    """Per-episode, per-dim quantile(s) ignoring non-finite values (lower order statistic).

    Episodes are grouped into length buckets (longest <= ``PAD_RATIO`` x shortest) and each
    bucket is sorted as one (n_group, width, d) block along the step axis, rows padded with
    NaN (sorted last): n log(L) work, no Python loop per episode, one sort serving every
    quantile asked. The q-quantile of a row with ``c`` finite values is its
    ``floor(q (c - 1))``-th smallest; NaN when c = 0.

    Each value is then rounded once through the affine key map of the earlier single-sort
    implementation (v -> e + (v - low) * 0.5 / span -> back, ~1e-10 of the dimension's
    range), so results stay bit-identical to it: the map is monotone, so the order
    statistic of the keys it sorted is the key of the order statistic.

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
    n_dims, n_episodes = values.shape[1], offsets.size - 1
    quantiles = quantile if isinstance(quantile, tuple) else (quantile,)
    picked = [np.full((n_episodes, n_dims), np.nan) for _ in quantiles]
    low, high = np.full(n_dims, np.nan), np.full(n_dims, np.nan)
    with np.errstate(all="ignore"):
        for group in _length_buckets(np.diff(offsets)):
            width = int(offsets[group[-1] + 1] - offsets[group[-1]])
            block = _sorted_block(values, offsets, group, width)
            start = _prefix_length(block, lambda v: v == -np.inf)
            stop = _prefix_length(block, lambda v: v < np.inf)  # -inf, finite | +inf, NaN
            counts = stop - start  # finite values per (episode, dim), (n_group, d)
            low = np.fmin(low, np.fmin.reduce(_at(block, start, counts > 0), axis=0))
            high = np.fmax(high, np.fmax.reduce(_at(block, stop - 1, counts > 0), axis=0))
            for q, out in zip(quantiles, picked, strict=True):
                k = start + np.floor(q * (counts - 1)).astype(np.int64)
                out[group] = _at(block, k, counts > 0)
        span = high - low
    rounded = [_key_round_trip(value, low, span) for value in picked]
    return tuple(rounded) if isinstance(quantile, tuple) else rounded[0]


PAD_RATIO = 1.25  # a length bucket pads its episodes by at most 25% (NaN, sorted last)


def _length_buckets(lengths: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Episode positions grouped so each group's longest is <= PAD_RATIO x its shortest.

    Greedy from the shortest episode: O(log(L_max / L_min)) groups, whatever the lengths.
    Empty episodes are in no group (their quantile is NaN).
    """
    order = np.argsort(lengths, kind="stable")
    order = order[lengths[order] > 0]
    sorted_lengths = lengths[order]
    groups, i = [], 0
    while i < order.size:
        cap = max(sorted_lengths[i] * PAD_RATIO, sorted_lengths[i] + 4)
        j = int(np.searchsorted(sorted_lengths, cap, side="right"))
        groups.append(order[i:j])
        i = j
    return groups


def _sorted_block(
    values: NDArray, offsets: NDArray[np.int64], group: NDArray[np.int64], width: int
) -> NDArray:
    """The group's steps as (n_group, width, d), each (episode, dim) row sorted along axis 1.

    Padding past an episode's end is NaN, so a row sorts as -inf, finite values, +inf, NaN
    (float32 stays float32: the order, hence every order statistic, is the same).
    """
    dtype = values.dtype if values.dtype in (np.float32, np.float64) else np.float64
    n_steps = values.shape[0]
    if group.size * width == n_steps and (np.diff(offsets) == width).all():  # one length
        block = np.array(values.reshape(group.size, width, -1), dtype=dtype)
    else:
        rows = offsets[:-1][group][:, None] + np.arange(width)[None, :]
        pad = rows >= offsets[1:][group][:, None]
        block = np.take(values, np.minimum(rows, n_steps - 1), axis=0).astype(dtype, copy=False)
        block[pad] = np.nan
    block.sort(axis=1)
    return block


def _prefix_length(block: NDArray, holds) -> NDArray[np.int64]:
    """Per (row, dim), how many leading steps of the sorted ``block`` satisfy ``holds``.

    ``holds`` must be true on a prefix of every sorted row; bisection reads
    O(log width) elements per row instead of the whole block.
    """
    width = block.shape[1]
    lo = np.zeros((block.shape[0], block.shape[2]), np.int64)
    hi = np.full_like(lo, width)
    with np.errstate(invalid="ignore"):
        if not holds(block[:, 0].astype(np.float64)).any():
            return lo
        if holds(block[:, -1].astype(np.float64)).all():
            return hi
        while (lo < hi).any():
            mid = (lo + hi) // 2
            inside = holds(_at(block, np.minimum(mid, width - 1), None)) & (mid < hi)
            lo = np.where(inside, mid + 1, lo)
            hi = np.where(inside | (mid >= hi), hi, mid)
    return lo


def _at(block: NDArray, step: NDArray[np.int64], keep: NDArray[np.bool_] | None) -> NDArray:
    """block[i, step[i, j], j] as float64, (n_group, d); NaN where not ``keep``."""
    n_rows, width, n_dims = block.shape
    base = np.arange(n_rows)[:, None] * (width * n_dims) + np.arange(n_dims)[None, :]
    value = block.reshape(-1)[base + np.clip(step, 0, width - 1) * n_dims].astype(np.float64)
    return value if keep is None else np.where(keep, value, np.nan)


def _key_round_trip(
    value: NDArray[np.float64], low: NDArray[np.float64], span: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, d) order statistics rounded as the keys e + (v - low) * (0.5 / span) were."""
    low = np.where(np.isfinite(low), low, 0.0)
    span = np.where(np.isfinite(span) & (span > 0), span, 1.0)
    episode = np.arange(value.shape[0], dtype=np.float64)[:, None]
    with np.errstate(all="ignore"):
        chosen = ((value - low) * (0.5 / span) + episode) - episode
        return low + 2.0 * chosen * span  # NaN stays NaN


def nan_median_rows(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Median over axis 0 ignoring NaN; NaN (silently) for an all-NaN column, shape (d,)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return (
            np.nanmedian(values, axis=0) if values.shape[0] else np.full(values.shape[1:], np.nan)
        )


def noise_floor(values: NDArray) -> NDArray[np.float64]:
    """``NOISE_ULPS`` float32 ULPs at each dimension's largest finite magnitude, shape (d,)."""
    values = np.asarray(values)
    with np.errstate(invalid="ignore"):
        magnitude = np.fmax(
            np.abs(column_reduce(np.fmax, values)), np.abs(column_reduce(np.fmin, values))
        )  # NaN-ignoring; NaN only for an all-NaN dim, inf only if an inf is present
        if not np.isinf(magnitude).any():
            magnitude = np.where(np.isnan(magnitude), 0, magnitude)
        else:
            magnitude = np.where(np.isfinite(values), np.abs(values), 0.0).max(axis=0, initial=0.0)
    magnitude = magnitude.astype(np.float32)
    return NOISE_ULPS * np.spacing(magnitude).astype(np.float64)


def moving_steps(
    values: NDArray, offsets: NDArray[np.int64], noise: NDArray[np.float64]
) -> NDArray[np.float64]:
    """|Δx| per step and dim, NaN where the change is within ``noise`` (or not finite)."""
    with np.errstate(all="ignore"):
        steps = step_diff(values, offsets)
        np.abs(steps, out=steps)
        np.copyto(steps, np.nan, where=~(steps > noise))
    return steps


def _column_scales(values: NDArray, offsets: NDArray[np.int64]) -> dict[str, NDArray]:
    noise = noise_floor(values)
    moving = moving_steps(values, offsets, noise)
    with np.errstate(all="ignore"):
        # medians over per-episode statistics: one episode (a noisy copy in a quantized
        # dataset) moves neither the quantum nor the step by more than one rank
        low_q, median_q = episode_quantile(moving, offsets, (RESOLUTION_QUANTILE, 0.5))
        resolution, step = nan_median_rows(low_q), nan_median_rows(median_q)
    del moving
    # no finite moving step anywhere <=> no episode has a quantile of its moving steps
    static = np.isnan(low_q).all(axis=0)
    step = np.where(static, np.inf, np.fmax(step, resolution))
    return {
        "step": step,
        "range": _range_scale(values, resolution, static),
        "resolution": resolution,
        "noise": noise,
        "static": static,
    }


def _range_scale(
    values: NDArray, resolution: NDArray[np.float64], static: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """IQR per dim (full range when 0), >= RANGE_FLOOR_QUANTA quanta; max(|median|, 1) if static.

    One vectorized percentile call over all dims (a 10,000-D action is one call, not 10,000).
    """
    # (d, m) C-contiguous float64 in one copy: each dim's partition runs over one memory run
    sample = np.array(quantile_sample(values).T, dtype=np.float64, order="C")
    finite = np.isfinite(sample)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN dims -> NaN, handled below
        if finite.all():
            q25, q50, q75 = np.percentile(sample, [25, 50, 75], axis=1)
            low, high = sample.min(axis=1, initial=np.inf), sample.max(axis=1, initial=-np.inf)
        else:
            sample[~finite] = np.nan
            q25, q50, q75 = np.nanpercentile(sample, [25, 50, 75], axis=1)
            low, high = np.nanmin(sample, axis=1), np.nanmax(sample, axis=1)
    spread = np.where(q75 > q25, q75 - q25, high - low)
    spread = np.fmax(
        np.nan_to_num(spread, nan=0.0), RANGE_FLOOR_QUANTA * np.nan_to_num(resolution, nan=0.0)
    )
    spread = np.where(static, np.maximum(np.abs(np.nan_to_num(q50, nan=0.0)), 1.0), spread)
    return np.where(np.isfinite(spread) & (spread > 0), spread, 1.0)


def nominal_dt_s(batch: EpisodeBatch) -> float:
    """Nominal step interval: 1 / fps_hz if declared, else the median positive Δt."""
    if batch.fps_hz:
        return 1.0 / float(batch.fps_hz)
    with np.errstate(all="ignore"):
        dt = step_diff(batch.timestamp_s, batch.offsets)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(np.median(dt)) if dt.size else 1.0


def dataset_scales(batch: EpisodeBatch) -> DatasetScales:
    """Measure :class:`DatasetScales` over every episode of ``batch``."""
    action = _column_scales(batch.action, batch.offsets)
    state = _column_scales(batch.state, batch.offsets) if batch.state is not None else None
    return DatasetScales(
        nominal_dt_s=nominal_dt_s(batch),
        action_step=action["step"],
        action_range=action["range"],
        action_resolution=action["resolution"],
        action_noise=action["noise"],
        action_static=action["static"],
        state_step=None if state is None else state["step"],
        state_range=None if state is None else state["range"],
        state_resolution=None if state is None else state["resolution"],
        state_noise=None if state is None else state["noise"],
        state_static=None if state is None else state["static"],
    )
