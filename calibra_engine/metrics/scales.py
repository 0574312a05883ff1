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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.background import SideBySide
from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._columns import moving_step_key
from calibra_engine.metrics._order_stats import episode_quantile, moving_step_quantile
from calibra_engine.metrics._segments import (
    column_reduce,
    memo,
    offsets_key,
    step_diff,
    transposed,
)

__all__ = [
    "DEAD_MIN_RANGE_QUANTA",
    "NOISE_ULPS",
    "OWN_STEP_QUANTILE",
    "RANGE_FLOOR_QUANTA",
    "REFERENCE_EPISODES",
    "RESOLUTION_QUANTILE",
    "DatasetScales",
    "dataset_scales",
    "episode_quantile",
    "moving_step_quantile",
    "moving_steps",
    "nan_median_rows",
    "noise_floor",
    "nominal_dt_s",
    "quantile_sample",
    "reference_episodes",
    "sorted_percentiles",
]

REFERENCE_EPISODES = 2000  # median scales: over at most this many evenly spaced episodes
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


def nan_median_rows(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Median over axis 0 ignoring NaN; NaN (silently) for an all-NaN column, shape (d,).

    All-NaN columns are left out of ``np.nanmedian`` instead of silencing its warning:
    ``warnings.catch_warnings`` is not thread-safe, and the audit runs stages side by side.
    """
    values = np.asarray(values)
    dtype = values.dtype if np.issubdtype(values.dtype, np.floating) else np.float64
    out = np.full(values.shape[1:], np.nan, dtype=dtype)
    if not values.shape[0]:
        return out
    has = ~np.isnan(values).all(axis=0)
    if has.all():
        return np.nanmedian(values, axis=0)
    if has.any():
        out[has] = np.nanmedian(values[:, has], axis=0)
    return out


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


def reference_episodes(n_episodes: int) -> NDArray[np.int64] | None:
    """The evenly spaced episodes that the median scales are taken over; None for all.

    Above ``REFERENCE_EPISODES`` episodes: ``unique(round(linspace(0, N - 1, 2000)))``, the
    sample the streamed audit and ``calibra watch`` measure their reference on. See
    docs/metrics.md, "Scales", for why 2,000 per-episode statistics fix a median.
    """
    if n_episodes <= REFERENCE_EPISODES:
        return None
    picks = np.linspace(0, n_episodes - 1, REFERENCE_EPISODES).round().astype(np.int64)
    return np.unique(picks)


OWN_STEP_QUANTILE = 0.95  # an episode's own motion: 95th percentile of its moving steps
# measured in one sort with the reference scales, read by the smoothness rules (memo)
SHARED_STEP_QUANTILES = (RESOLUTION_QUANTILE, 0.5, OWN_STEP_QUANTILE)


def _shared_moving_quantiles(
    values: NDArray, offsets: NDArray[np.int64], noise: NDArray[np.float64]
) -> tuple[NDArray[np.float64], ...]:
    """Every episode's moving-step quantiles at ``SHARED_STEP_QUANTILES``, from one sort.

    Each table is remembered (:func:`memo`, read-only) under :func:`moving_step_key`, so
    the smoothness rules read the median and 95th percentile instead of sorting again.
    """
    whole = ("moving_step_quantiles", offsets_key(offsets), noise.tobytes())

    def measure() -> tuple[NDArray[np.float64], ...]:
        tables = moving_step_quantile(values, offsets, noise, SHARED_STEP_QUANTILES)
        for quantile, table in zip(SHARED_STEP_QUANTILES, tables, strict=True):
            table.flags.writeable = False
            memo(values, moving_step_key(offsets, noise, quantile), lambda table=table: table)
        return tables

    return memo(values, whole, measure)


def _column_scales(
    values: NDArray, offsets: NDArray[np.int64], episodes: NDArray[np.int64] | None
) -> dict[str, NDArray]:
    noise = noise_floor(values)  # every step: a max, cheap and exact
    quantiles = (RESOLUTION_QUANTILE, 0.5)
    with np.errstate(all="ignore"):
        # medians over per-episode statistics: one episode (a noisy copy in a quantized
        # dataset) moves neither the quantum nor the step by more than one rank
        if episodes is None:
            low_q, median_q = _shared_moving_quantiles(values, offsets, noise)[:2]
        else:
            low_q, median_q = moving_step_quantile(
                values, offsets, noise, quantiles, episodes=episodes
            )
            low_q, median_q = low_q[episodes], median_q[episodes]
        # no finite moving step <=> no episode has a quantile of its moving steps
        static = np.isnan(low_q).all(axis=0)
        resolution, step = nan_median_rows(low_q), nan_median_rows(median_q)
        if episodes is not None and static.any():  # still in the sample: ask every episode
            dims = np.flatnonzero(static)
            every = moving_step_quantile(values[:, dims], offsets, noise[dims], quantiles)
            moves = ~np.isnan(every[0]).all(axis=0)
            resolution[dims[moves]] = nan_median_rows(every[0][:, moves])
            step[dims[moves]] = nan_median_rows(every[1][:, moves])
            static[dims[moves]] = False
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
    sample = quantile_sample(values)
    if sample.shape[0] and np.isfinite(sample).all():
        # each dim's sample sorted in its own dtype (float32: SIMD sort; the order is that
        # of the float64 values), then np.percentile's linear rule at the needed ranks
        rows = transposed(sample)
        rows.sort(axis=1)
        q25, q50, q75 = sorted_percentiles(rows, (25.0, 50.0, 75.0))
        low, high = rows[:, 0].astype(np.float64), rows[:, -1].astype(np.float64)
        return _spread(q25, q50, q75, low, high, resolution, static)
    n_dims = sample.shape[1]
    if not sample.shape[0]:  # no steps at all: unknown quartiles, empty extremes
        unknown, low, high = (
            np.full(n_dims, np.nan),
            np.full(n_dims, np.inf),
            np.full(n_dims, -np.inf),
        )
        return _spread(unknown, unknown, unknown, low, high, resolution, static)
    # (d, m) C-contiguous float64 in one copy: each dim's partition runs over one memory run
    sample = np.array(sample.T, dtype=np.float64, order="C")
    finite = np.isfinite(sample)
    sample[~finite] = np.nan
    q25, q50, q75, low, high = (np.full(n_dims, np.nan) for _ in range(5))
    has = finite.any(axis=1)  # all-NaN dims stay NaN (handled by _spread), with no warning
    if has.any():
        q25[has], q50[has], q75[has] = np.nanpercentile(sample[has], [25, 50, 75], axis=1)
        low[has], high[has] = np.nanmin(sample[has], axis=1), np.nanmax(sample[has], axis=1)
    return _spread(q25, q50, q75, low, high, resolution, static)


def _spread(
    q25: NDArray[np.float64],
    q50: NDArray[np.float64],
    q75: NDArray[np.float64],
    low: NDArray[np.float64],
    high: NDArray[np.float64],
    resolution: NDArray[np.float64],
    static: NDArray[np.bool_],
) -> NDArray[np.float64]:
    spread = np.where(q75 > q25, q75 - q25, high - low)
    spread = np.fmax(
        np.nan_to_num(spread, nan=0.0), RANGE_FLOOR_QUANTA * np.nan_to_num(resolution, nan=0.0)
    )
    spread = np.where(static, np.maximum(np.abs(np.nan_to_num(q50, nan=0.0)), 1.0), spread)
    return np.where(np.isfinite(spread) & (spread > 0), spread, 1.0)


def sorted_percentiles(
    rows: NDArray, percentiles: tuple[float, ...]
) -> tuple[NDArray[np.float64], ...]:
    """``np.percentile(rows, percentiles, axis=1)`` of rows already sorted along axis 1.

    The "linear" rule (Hyndman & Fan type 7, numpy's default) read off the sorted rows at
    the two ranks around ``(m - 1) q``, with numpy's interpolation arithmetic, so the result
    is bit-identical to np.percentile (tests/metrics/test_scales.py checks it) without the
    selection passes over every value. Rows must be finite, m >= 1.

    Parameters
    ----------
    rows : ndarray of shape (d, m), sorted along axis 1
    percentiles : tuple of float in [0, 100]
    """
    n_values = rows.shape[1]
    out = []
    for percentile in percentiles:
        virtual = (n_values - 1) * (np.float64(percentile) / 100.0)
        below = int(np.floor(virtual))
        above = below + 1
        if virtual >= n_values - 1:
            below = above = n_values - 1
        gamma = virtual - below
        a = rows[:, below].astype(np.float64)
        b = rows[:, above].astype(np.float64)
        diff = b - a
        out.append(b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma)
    return tuple(out)


def nominal_dt_s(batch: EpisodeBatch) -> float:
    """Nominal step interval: 1 / fps_hz if declared, else the median positive Δt."""
    if batch.fps_hz:
        return 1.0 / float(batch.fps_hz)
    with np.errstate(all="ignore"):
        dt = step_diff(batch.timestamp_s, batch.offsets)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(np.median(dt)) if dt.size else 1.0


def dataset_scales(batch: EpisodeBatch) -> DatasetScales:
    """Measure :class:`DatasetScales` over the episodes of ``batch``.

    Noise floors, static dims and ranges read every step; step and quantum are medians of
    per-episode statistics over :func:`reference_episodes` (every episode up to 2,000).
    """
    picks = reference_episodes(batch.n_episodes)
    with SideBySide() as side:  # the two columns are independent: the state's on a thread
        measuring = None
        if batch.state is not None:
            measuring = side.start(_column_scales, batch.state, batch.offsets, picks)
        action = _column_scales(batch.action, batch.offsets, picks)
    state = None if measuring is None else measuring.result()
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
