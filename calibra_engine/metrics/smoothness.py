"""Control smoothness: log dimensionless jerk, jerk spikes and velocity discontinuities."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import OptionError
from calibra_engine.metrics._blocks import (
    Block,
    OrderStats,
    block_order_stats,
    finish_quantile,
    step_diff_rows,
    sum_of_squares,
)
from calibra_engine.metrics._columns import (
    Column,
    batch_shared,
    moving_step_key,
    share_step_speed,
    speed_key,
    speed_rows,
    stored_column,
)
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
    memo,
    segment_count,
    segment_max,
    segment_median,
    segment_sum,
    step_diff,
)
from calibra_engine.metrics.impulses import (
    left_out_steps,
    median_upper_bound,
    monotone_steps,
)
from calibra_engine.metrics.scales import (
    DatasetScales,
    dataset_scales,
    nan_median_rows,
)

__all__ = [
    "JerkSpikes",
    "SmoothnessScales",
    "VelocityDiscontinuities",
    "jerk_spikes",
    "ldlj",
    "ldlj_segments",
    "ldlj_windowed",
    "smoothness_scales",
    "velocity_discontinuities",
]

JERK_QUANTILE = 0.90  # per-episode jerk scale: bulk of |Δ³a|, robust to <~2% spike-affected steps
SPEED_QUANTILE = 0.95  # per-episode speed scale: a "fast" step of the episode
OWN_JERK_QUANTILE = 0.50  # an episode's own jerk: median |Δ³|, robust to spikes on < 50% of rows
OWN_STEP_QUANTILE = 0.95  # an episode's own motion: 95th percentile of its moving steps
DITHER_JERK_QUANTA = 8.0  # |Δ³| of a one-quantum dither is <= 4 quanta; 8 allows two quanta
LEVEL_CHANGE_JERK_STEPS = 2.0  # |Δ³| of a level change of h is 2h: one typical step is motion
DITHER_IMPULSE_QUANTA = 1.0  # an out-and-back of one quantum is dither, never an impulse
VELOCITY_CONTROLS = ("delta", "velocity")  # the command is a velocity: jerk = Δ² of it


@dataclass(frozen=True)
class SmoothnessScales:
    """Pooled dataset-level scales for step-unit jerk and velocity (one column).

    Attributes
    ----------
    step : ndarray of shape (d,)
        Per-dim step scale (``DatasetScales.action_step`` / ``state_step``), column units.
    jerk : ndarray of shape (d,)
        Per-dim upper 75% confidence bound of the median over episodes
        (:func:`~calibra_engine.metrics.impulses.median_upper_bound`) of each episode's 90th
        percentile of the jerk |Δ³x| over the steps where the dim moves (|Δ²x| of a
        delta/velocity command; an episode holding the dim still counts 0); column units.
        :func:`jerk_spikes` floors it (see there).
    speed : float
        Upper 75% bound of the median over episodes of each episode's 95th percentile of
        ‖Δx / velocity_step‖ (dimensionless), floored at 1 (one typical step of one dim).
    resolution : ndarray of shape (d,)
        Quantum per dim (``DatasetScales.resolution``); 0 for static or uncovered dims.
    noise : ndarray of shape (d,)
        Float32 rounding floor per dim (``DatasetScales.noise``).
    large_step : ndarray of shape (d,) or None
        Median over episodes of each episode's 95th-percentile moving |Δx| (column units): a
        fast step of the dataset, which vouches for an out-and-back no larger than
        ``impulse_own_steps`` of it. None: unknown (every out-and-back needs the episode).
    velocity_step : ndarray of shape (d,) or None
        The unit velocities are measured in: the upper 75% bound of the median over episodes
        of each episode's median moving |Δx| (|x| of a velocity command), at least ``step``
        (the resolution for a velocity command); +inf on static dims. None: ``step``.
    """

    step: NDArray[np.float64]
    jerk: NDArray[np.float64]
    speed: float
    resolution: NDArray[np.float64] | None = None
    noise: NDArray[np.float64] | None = None
    large_step: NDArray[np.float64] | None = None
    velocity_step: NDArray[np.float64] | None = None


def _column_scales(
    batch: EpisodeBatch, column: str, scales: DatasetScales
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(step, range) scales of ``column``; ones for a column DatasetScales does not cover."""
    if column == "action":
        return scales.action_step, scales.action_range
    if column == "state" and scales.state_step is not None and scales.state_range is not None:
        return scales.state_step, scales.state_range
    n_dims = stored_column(batch, column).shape[1]
    return np.ones(n_dims), np.ones(n_dims)


def _jerk_order(batch: EpisodeBatch, column: str) -> int:
    """Differences of the column that make a jerk: 3 of positions, 2 of a velocity command.

    Under delta/velocity control (``DatasetSource.control``) the action already is the
    velocity of the motion, so its third difference would be the fourth derivative of the
    position (an OSC delta command is noisy there by construction); its second is the jerk.
    """
    commands_velocity = column == "action" and batch.source.control in VELOCITY_CONTROLS
    return 2 if commands_velocity else 3


def _motion(values: NDArray[np.float64], first: NDArray[np.float64], order: int) -> NDArray:
    """Δx of the motion per (d, n) row: the step of a position, the velocity command itself."""
    return first if order == 3 else values


def _abs_jerk(motion: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """|Δ²| of the motion's Δx (|Δ³x| of positions), (d, n_rows)."""
    third = step_diff_rows(step_diff_rows(motion, offsets), offsets)
    return np.abs(third, out=third)


def _within_episode_or(mask: NDArray[np.bool_], block: Block, span: int) -> NDArray[np.bool_]:
    """mask[:, t] | ... | mask[:, t - span] of a (d, n) block, never across an episode start."""
    step = np.arange(mask.shape[1]) - np.repeat(block.offsets[:-1], block.lengths)
    out = mask.copy()
    for k in range(1, span + 1):
        out[:, k:] |= mask[:, :-k] & (step[k:] >= k)
    return out


def _moving_jerk(
    jerk: NDArray[np.float64], motion: NDArray[np.float64], noise: NDArray, block: Block
) -> NDArray[np.float64]:
    """``jerk`` where one of the three motion steps it spans moves beyond rounding, else NaN.

    A dim that holds still most of an episode (a hand between grasps) has |Δ³| = 0 there;
    a percentile over all steps would measure how often it moves, not how it moves.
    """
    with np.errstate(invalid="ignore"):
        moving = np.abs(motion) > noise[:, None]
    out = jerk.copy()
    out[~_within_episode_or(moving, block, 2)] = np.nan
    return out


def _still_as_zero(per_episode: NDArray, moving: OrderStats, every: OrderStats) -> NDArray:
    """Per-episode jerk, 0 where an episode has jerk values (``every``) but never moves there.

    Holding a dim still is zero jerk, not an unknown one; an episode without any finite
    jerk of the dim (too short, all NaN) stays unknown (NaN).
    """
    still = (moving.counts == 0) & (every.counts > 0)
    return np.where(still, 0.0, per_episode)


def _velocity_step(
    step: NDArray[np.float64], floor: NDArray[np.float64], per_episode: NDArray
) -> NDArray[np.float64]:
    bound = np.nan_to_num(median_upper_bound(per_episode), nan=0.0)
    return np.where(np.isfinite(step), np.fmax(bound, floor), np.inf)


def _beyond(size: NDArray[np.float64], noise: NDArray[np.float64]) -> NDArray[np.float64]:
    """``size`` (d, n) where it exceeds ``noise`` (as scales.moving_steps), else NaN; in place."""
    with np.errstate(invalid="ignore"):
        size[~(size > noise[:, None])] = np.nan
    return size


def _episode_speeds(
    batch: EpisodeBatch, values: Column, unit: NDArray[np.float64], order: int
) -> NDArray[np.float64]:
    """(N,) each episode's 95th percentile of ‖Δx / unit‖ (the motion of a velocity command)."""
    speed_stats = OrderStats.empty(batch.n_episodes, 1, (SPEED_QUANTILE,))
    with np.errstate(all="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            motion = _motion(rows, step_diff_rows(rows, block.offsets), order)
            block_order_stats(speed_rows(motion, unit)[None, :], block, speed_stats)
    return finish_quantile(speed_stats, SPEED_QUANTILE)[:, 0]


def smoothness_scales(
    batch: EpisodeBatch, *, column: str = "action", scales: DatasetScales | None = None
) -> SmoothnessScales:
    """Measure :class:`SmoothnessScales` over every step of ``batch``.

    Watch mode should measure these once on the dataset so far and pass them to
    :func:`jerk_spikes` / :func:`velocity_discontinuities`, like ``DatasetScales``.
    Every scale is an order statistic over per-episode statistics (a median, or the upper
    75% confidence bound of one), so one episode moves it by at most one rank (bounded
    influence: faulting or removing other episodes cannot move a verdict).
    The per-episode statistics are kept with ``batch`` for those kernels (same values).
    """
    scales = dataset_scales(batch) if scales is None else scales
    step, _ = _column_scales(batch, column, scales)
    values = Column(batch, column)
    n_dims, n_episodes = values.n_dims, batch.n_episodes
    order = _jerk_order(batch, column)
    noise = scales.noise(column, n_dims)
    resolution = scales.resolution(column, n_dims)
    jerk_stats = OrderStats.empty(n_episodes, n_dims, (JERK_QUANTILE,))
    own_stats = OrderStats.empty(n_episodes, n_dims, (OWN_JERK_QUANTILE,))
    step_stats = OrderStats.empty(n_episodes, n_dims, (0.5, OWN_STEP_QUANTILE))
    motion_stats = step_stats if order == 3 else OrderStats.empty(n_episodes, n_dims, (0.5,))
    step_speed = np.empty(batch.n_steps)  # ‖Δx / step‖: final speed and idle spans read it
    with np.errstate(all="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            step_speed[block.rows] = speed_rows(first, step)
            motion = _motion(rows, first, order)
            jerk = _abs_jerk(motion, block.offsets)
            known = values.third_counts(block) if order == 3 else None
            block_order_stats(jerk, block, own_stats, known)
            block_order_stats(_moving_jerk(jerk, motion, noise, block), block, jerk_stats)
            block_order_stats(_beyond(np.abs(first, out=first), noise), block, step_stats)
            if order == 2:
                block_order_stats(_beyond(np.abs(motion), noise), block, motion_stats)
        share_step_speed(values.stored, batch.offsets, step, step_speed)
        per_episode_jerk = _still_as_zero(
            finish_quantile(jerk_stats, JERK_QUANTILE), jerk_stats, own_stats
        )
        jerk = median_upper_bound(per_episode_jerk)
        own_step = finish_quantile(step_stats, OWN_STEP_QUANTILE)
        floor = step if order == 3 else resolution
        velocity_step = _velocity_step(step, floor, finish_quantile(motion_stats, 0.5))
        per_episode_speed = _episode_speeds(batch, values, velocity_step, order)
        speed_scale = float(median_upper_bound(per_episode_speed[:, None])[0])
    shared = batch_shared(batch)
    shared[("own_jerk", column, order)] = finish_quantile(own_stats, OWN_JERK_QUANTILE)
    shared[speed_key(column, velocity_step)] = per_episode_speed
    own_step.flags.writeable = False  # the p95 moving step jerk_spikes reads (same bits)
    memo(values.stored, moving_step_key(batch.offsets, noise, OWN_STEP_QUANTILE), lambda: own_step)
    return SmoothnessScales(
        step=np.asarray(step, np.float64),
        jerk=np.nan_to_num(jerk, nan=0.0),
        speed=max(speed_scale, 1.0) if np.isfinite(speed_scale) else 1.0,
        resolution=resolution,
        noise=noise,
        large_step=nan_median_rows(own_step),
        velocity_step=velocity_step,
    )


# -- LDLJ ------------------------------------------------------------------------------------
def _derivative(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Backward difference quotient at interval midpoints of (d, n) rows: (d/dt, midpoint_s, Δt_s)."""
    dt_s = step_diff(time_s, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        dt_s = np.where(dt_s > 0, dt_s, np.nan)  # repeated/backwards stamps: missing
        rate = step_diff_rows(values, offsets)
        rate /= dt_s[None, :]
    return rate, time_s - 0.5 * dt_s, dt_s


def ldlj_segments(
    values: NDArray[np.float64], timestamp_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    """LDLJ of each segment ``offsets[i]:offsets[i+1]`` of float64 arrays (kernel of :func:`ldlj`).

    Parameters
    ----------
    values : ndarray of shape (n_steps, d), float64
        Already scale-normalized trajectory; non-finite entries are missing.
    timestamp_s : ndarray of shape (n_steps,), float64
    offsets : ndarray of shape (n_segments + 1,), int64

    Returns
    -------
    ndarray of shape (n_segments,)

    Notes
    -----
    ``EpisodeBatch`` stores actions as float32, whose rounding (~1e-7 relative) swamps the
    third difference of a smooth motion sampled at ≳ 500 Hz; call this on float64 data for
    such rates. At robot control rates (10–100 Hz) float32 is harmless.
    """
    rows = np.array(np.asarray(values).T, dtype=np.float64, order="C")
    return _ldlj_rows(rows, np.asarray(timestamp_s, np.float64), offsets)


def _ldlj_rows(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    """:func:`ldlj_segments` of a (d, n_steps) float64 column."""
    velocity, velocity_s, dt_s = _derivative(values, time_s, offsets)
    acceleration, acceleration_s, _ = _derivative(velocity, velocity_s, offsets)
    jerk, _, jerk_dt_s = _derivative(acceleration, acceleration_s, offsets)
    speed = np.sqrt(sum_of_squares(velocity))
    jerk_sq = sum_of_squares(jerk) * jerk_dt_s  # rectangle rule, NaN rows skipped
    peak_speed = segment_max(speed, offsets)
    integral = segment_sum(jerk_sq, offsets)
    n_jerk = segment_count(np.isfinite(jerk_sq), offsets)
    n_dt = segment_count(np.isfinite(dt_s), offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        duration_s = np.diff(offsets) * segment_sum(dt_s, offsets) / n_dt  # n · mean Δt
        dlj = duration_s**3 / peak_speed**2 * integral
        out = -np.log(dlj)
    ok = (n_jerk > 0) & np.isfinite(out) & (integral > 0)
    return np.where(ok, out, np.nan)


def ldlj(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float | None = None,
) -> NDArray[np.float64]:
    """Log dimensionless jerk per episode; closer to zero is smoother.

    LDLJ = −ln( (T³ / v_peak²) ∫ ‖d³x/dt³‖² dt ) with x the column divided per dim by
    ``scales`` range (so dims in ticks and radians weigh alike) and v_peak = max ‖dx/dt‖.
    Convention (reproduces the published values): each derivative is the backward difference
    quotient over the actual Δt, placed at the interval midpoint (so velocity, acceleration,
    jerk have n−1, n−2, n−3 samples); the integral is the rectangle rule Σ ‖j_k‖² Δt_k; and
    T = n · mean(Δt) (n samples, i.e. n·dt at a uniform rate, as in the authors' code).
    Golden: Gaussian speed exp(−5t²), t ∈ [−1, 1) at 100 Hz → −5.8163 (paper code: −5.8164);
    minimum-jerk reach at 1 kHz over ≥ 1 s → −ln(204.8) = −5.322 within 0.007.
    Steps with non-finite values or Δt ≤ 0 are missing: derivatives touching them are NaN
    and skipped.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d): ``action``, ``state`` or an ``extras`` key.
    scales : DatasetScales or None, default=None
        Per-dim range scales; measured on ``batch`` when None.
    window_s : float or None, default=None
        None: one value over the whole episode (length-biased: it falls with the number of
        sub-movements). A duration: :func:`ldlj_windowed` with that window.

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN where an episode has fewer than 4 usable steps, never moves, or has zero jerk.

    References
    ----------
    Balasubramanian, Melendez-Calderon, Roby-Brami, Burdet (2015), "On the analysis of
    movement smoothness", J. NeuroEng. Rehabil. 12:112 (peak-speed normalised DLJ; sign
    chosen so that higher is smoother, −ln of the positive jerk cost).
    """
    if window_s is not None:
        return ldlj_windowed(batch, column=column, scales=scales, window_s=window_s)
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    values = Column(batch, column)
    out = np.empty(batch.n_episodes)
    for block in values.blocks:  # segments are independent: each block gives the same values
        block_values = values.values(block)
        block_values /= range_scale[:, None]
        out[block.episodes] = _ldlj_rows(
            block_values,
            batch.timestamp_s[block.rows],
            block.offsets,
        )
    return out


def ldlj_windowed(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float = 2.0,
) -> NDArray[np.float64]:
    """Median LDLJ over fixed non-overlapping windows of each episode (primary LDLJ value).

    Windows hold ``w = round(window_s / nominal_dt_s)`` steps (at least 4); an episode with n
    steps gets ``max(n // w, 1)`` windows and the remainder joins its last window, so every
    window spans [w, 2w) steps except in episodes shorter than w. Each window is scored
    independently with the :func:`ldlj` convention; NaN windows are skipped by the median.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Range scales and ``nominal_dt_s``; measured on ``batch`` when None.
    window_s : float, default=2.0
        Window length in seconds (about one reach-and-grasp sub-movement).

    Returns
    -------
    ndarray of shape (n_episodes,)

    Raises
    ------
    OptionError
        ``window_s`` is not positive.

    References
    ----------
    Balasubramanian et al. (2015), J. NeuroEng. Rehabil. 12:112 (LDLJ; its dependence on
    the number of sub-movements motivates scoring fixed windows).
    """
    if not window_s > 0:
        raise OptionError(f"window_s must be > 0 seconds; found {window_s}")
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    window_steps = max(round(window_s / scales.nominal_dt_s), 4)
    lengths = batch.lengths
    n_windows = np.maximum(lengths // window_steps, 1)
    window_offsets = offsets_from_lengths(n_windows)  # episode e: windows w_e .. w_{e+1} - 1
    window_lengths = np.full(int(window_offsets[-1]), window_steps, dtype=np.int64)
    window_lengths[window_offsets[1:] - 1] = lengths - (n_windows - 1) * window_steps
    values = Column(batch, column)
    per_window = np.empty(window_lengths.size)
    for block in values.blocks:  # windows are independent: each block gives the same values
        windows = slice(
            int(window_offsets[block.episodes.start]), int(window_offsets[block.episodes.stop])
        )
        block_values = values.values(block)
        block_values /= range_scale[:, None]
        per_window[windows] = _ldlj_rows(
            block_values,
            batch.timestamp_s[block.rows],
            offsets_from_lengths(window_lengths[windows]),
        )
    return segment_median(per_window, window_offsets)


# -- jerk spikes ------------------------------------------------------------------------------
@dataclass(frozen=True)
class JerkSpikes:
    """Jerk-spike events per episode.

    Attributes
    ----------
    rate : ndarray of shape (n_episodes,), float64
        Events per step (``count / n_steps``).
    count : ndarray of shape (n_episodes,), int64
        Spike events (adjacent over-threshold steps merged into one).
    spikes : StepRanges
        One 1-step range per event at its centre step.
    spike_rows : ndarray of shape (n_events,), int64
        Global row of each event's centre step.
    jerk_magnitude : ndarray of shape (n_steps,), float64
        max over dims of |Δ³x_d| / jerk scale_d; NaN on the first 3 steps of an episode.
    threshold : float
        The magnitude above which a step is a spike.
    """

    rate: NDArray[np.float64]
    count: NDArray[np.int64]
    spikes: StepRanges
    spike_rows: NDArray[np.int64]
    jerk_magnitude: NDArray[np.float64]
    threshold: float


def _merge_events(runs: StepRanges, *, max_gap_steps: int) -> StepRanges:
    """Merge runs of one episode separated by at most ``max_gap_steps`` steps."""
    if runs.start_step.size == 0:
        return runs
    new = np.ones(runs.start_step.size, dtype=bool)
    new[1:] = (runs.episode_position[1:] != runs.episode_position[:-1]) | (
        runs.start_step[1:] - runs.stop_step[:-1] > max_gap_steps
    )
    first = np.flatnonzero(new)
    stop = np.maximum.reduceat(runs.stop_step, first)
    return StepRanges(runs.episode_position[first], runs.start_step[first], stop)


def jerk_thresholds(pooled: SmoothnessScales, *, spike_magnitude: float) -> NDArray[np.float64]:
    """Per-dim |Δ³x| above which a step is a spike against the dataset, shape (d,).

    ``max(spike_magnitude · jerk, 8 · quantum, 2 · step)``: a spike is a third difference
    larger than ``spike_magnitude`` typical jerks of the dataset, larger than any dither of
    up to two quanta (a one-quantum dither has |Δ³| <= 4 quanta), and larger than a level
    change of one typical moving step (|Δ³| = 2h for a step of h), which is how binary
    grippers and sparse quantized dims move. A static dim (step = inf) never spikes.
    """
    resolution = np.zeros_like(pooled.step) if pooled.resolution is None else pooled.resolution
    return np.fmax(
        np.fmax(spike_magnitude * pooled.jerk, DITHER_JERK_QUANTA * resolution),
        LEVEL_CHANGE_JERK_STEPS * pooled.step,
    )


def _shifted_or(mask: NDArray[np.bool_], step_in_episode: NDArray, span: int) -> NDArray:
    """mask[t] | mask[t-1] | ... | mask[t-span], never across an episode start."""
    out = mask.copy()
    for k in range(1, span + 1):
        out[k:] |= mask[:-k] & (step_in_episode[k:] >= k)
    return out


def impulse_heights(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray:
    """One-sample out-and-back height per step and dim, shape (n_steps, d).

    ``min(|x_t − x_{t−1}|, |x_t − x_{t+1}|)`` where x_t lies on the same side of both
    neighbours, else 0; NaN at episode edges. A level change (a gripper closing) is 0.
    """
    return np.ascontiguousarray(_heights(step_diff(values, offsets).T).T)


def _heights(back: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`impulse_heights` of (d, n) rows from ``back`` = Δx (NaN on first steps)."""
    height = np.empty_like(back)
    height[:, -1:] = np.nan
    if back.shape[1] > 1:
        inner = height[:, :-1]
        size = np.abs(back)
        np.minimum(size[:, :-1], size[:, 1:], out=inner)  # NaN where a neighbour is missing
        with np.errstate(invalid="ignore"):
            # x_t lies beyond both neighbours when the step in and the step out reverse
            same_side = back[:, :-1] * back[:, 1:] >= 0  # False where missing: stays NaN
        np.copyto(inner, 0.0, where=same_side)
    return height


def _impulses(back: NDArray[np.float64], limit: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Steps whose out-and-back height exceeds ``limit`` on some dim, from (d, n) Δx rows.

    ``impulse_heights(...) > limit`` without the heights: min(|a|, |b|) > limit is
    |a| > limit and |b| > limit, and a zero height (no reversal) never exceeds a limit >= 0.
    """
    out = np.zeros(back.shape[1], dtype=bool)
    if back.shape[1] > 1:
        with np.errstate(invalid="ignore"):
            big = np.abs(back) > limit  # False where missing, as a NaN height
            hit = back[:, :-1] * back[:, 1:] < 0  # the step in and the step out reverse
        hit &= big[:, :-1]
        hit &= big[:, 1:]
        out[:-1] = hit.any(axis=0)
    return out


def _impulse_limits(
    pooled: SmoothnessScales, own_steps: float, own_step: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, d) out-and-back height above which a step is an impulse of its episode.

    ``own_steps`` x the episode's own p95 moving step, floored at one quantum and the noise
    floor; +inf on static dims (they never spike).
    """
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    resolution = np.zeros_like(pooled.step) if pooled.resolution is None else pooled.resolution
    floor = np.fmax(DITHER_IMPULSE_QUANTA * resolution, noise)
    own = np.fmax(np.nan_to_num(own_step, nan=0.0), floor)  # (N, d)
    own = np.where(np.isfinite(pooled.step), own, np.inf)
    return own_steps * own


def _own_scales(
    batch: EpisodeBatch, values: Column, column: str, noise: NDArray[np.float64], order: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, d) each episode's median |Δ³x| (NaN as 0) and 95th percentile moving |Δx|.

    The median comes from :func:`smoothness_scales` when it measured this batch, the
    percentile from whoever measured it first (:func:`moving_step_key`); what is missing is
    measured in one pass over the blocks.
    """
    own_jerk = batch_shared(batch).get(("own_jerk", column, order))
    measured: dict[str, NDArray[np.float64]] = {}

    def measure() -> NDArray[np.float64]:
        measured.update(_measure_own(batch, values, noise, order, jerk=own_jerk is None, step=True))
        return measured["step"]

    key = moving_step_key(batch.offsets, noise, OWN_STEP_QUANTILE)
    own_step = memo(values.stored, key, measure)
    if own_jerk is None:
        if "jerk" not in measured:
            measured.update(_measure_own(batch, values, noise, order, jerk=True, step=False))
        own_jerk = measured["jerk"]
        batch_shared(batch)[("own_jerk", column, order)] = own_jerk
    return np.nan_to_num(own_jerk, nan=0.0), own_step


def _measure_own(
    batch: EpisodeBatch,
    values: Column,
    noise: NDArray[np.float64],
    order: int,
    *,
    jerk: bool,
    step: bool,
) -> dict[str, NDArray[np.float64]]:
    """The median |jerk| (``jerk``) and p95 moving |Δx| (``step``) per episode, (N, d)."""
    n_episodes, n_dims = batch.n_episodes, values.n_dims
    jerk_stats = OrderStats.empty(n_episodes, n_dims, (JERK_QUANTILE, OWN_JERK_QUANTILE))
    step_stats = OrderStats.empty(n_episodes, n_dims, (OWN_STEP_QUANTILE,))
    with np.errstate(invalid="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            if jerk:
                third = _abs_jerk(_motion(rows, first, order), block.offsets)
                known = values.third_counts(block) if order == 3 else None
                block_order_stats(third, block, jerk_stats, known)
            if step:
                moving = np.abs(first, out=first)
                moving[~(moving > noise[:, None])] = np.nan  # as scales.moving_steps
                block_order_stats(moving, block, step_stats)
    out = {}
    if jerk:
        out["jerk"] = finish_quantile(jerk_stats, OWN_JERK_QUANTILE)
    if step:
        out["step"] = finish_quantile(step_stats, OWN_STEP_QUANTILE)
        out["step"].flags.writeable = False  # shared
    return out


def _reversing_above(back: NDArray[np.float64], limit: NDArray) -> NDArray[np.bool_]:
    """(d, n) out-and-back height above ``limit`` at each step, from Δx rows (as _impulses)."""
    out = np.zeros(back.shape, dtype=bool)
    if back.shape[1] > 1:
        with np.errstate(invalid="ignore"):
            big = np.abs(back) > limit  # False where missing, as a NaN height
            hit = back[:, :-1] * back[:, 1:] < 0  # the step in and the step out reverse
        hit &= big[:, :-1]
        hit &= big[:, 1:]
        out[:, :-1] = hit
    return out


def _dataset_vouch(pooled: SmoothnessScales, own_steps: float) -> NDArray[np.float64]:
    """(d, 1) ``own_steps`` x the dataset's fast step (floored as :func:`_impulse_limits`).

    +inf where the fast step is unknown (``large_step`` None) or the dim is static.
    """
    if pooled.large_step is None:
        return np.full((pooled.step.size, 1), np.inf)
    return _impulse_limits(pooled, own_steps, pooled.large_step[None, :]).T


@dataclass
class _Suspects:
    """Out-and-backs nothing vouches for, gathered block by block."""

    rows: list[NDArray[np.int64]]
    dims: list[NDArray[np.int64]]
    heights: list[NDArray[np.float64]]
    n_left: NDArray[np.int64]  # (N, d) steps left out of the episode's own scale
    n_moving: NDArray[np.int64]  # (N, d) moving steps (episodes of blocks with suspects)
    rest: OrderStats  # moving |Δx| without the suspects' steps

    @staticmethod
    def empty(n_episodes: int, n_dims: int) -> _Suspects:
        """None gathered yet."""
        rest = OrderStats.empty(n_episodes, n_dims, (OWN_STEP_QUANTILE,))
        counts = np.zeros((n_episodes, n_dims), np.int64)
        return _Suspects([], [], [], counts, counts.copy(), rest)


def _gather_suspects(
    first: NDArray[np.float64],
    block: Block,
    pooled: SmoothnessScales,
    own_steps: float,
    dataset_vouch: NDArray[np.float64],
    out: _Suspects,
) -> None:
    """Add the block's out-and-backs that nothing vouches for to ``out``.

    A suspect is above ``own_steps`` x both the dataset's fast step (``dataset_vouch``) and
    its episode's largest monotone step (:func:`~calibra_engine.metrics.impulses.monotone_steps`:
    a reach, a gripper closing), floored at a quantum. The monotone steps are only looked at
    in blocks with an out-and-back above the dataset's fast step (rare in clean data).
    """
    candidate = _reversing_above(first, dataset_vouch)
    if not candidate.any():
        return
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    starts = block.offsets[:-1]
    steady = np.nan_to_num(monotone_steps(first, noise), nan=0.0)
    monotone = np.maximum.reduceat(steady, starts, axis=1)  # (d, episodes of the block)
    own_vouch = _impulse_limits(pooled, own_steps, monotone.T).T
    candidate &= _reversing_above(first, np.repeat(own_vouch, block.lengths, axis=1))
    if not candidate.any():
        return
    dims, local = np.nonzero(candidate)
    size = np.abs(first)
    out.rows.append(local + block.rows.start)
    out.dims.append(dims)
    out.heights.append(np.minimum(size[dims, local], size[dims, local + 1]))
    left = left_out_steps(candidate)
    out.n_left[block.episodes] = np.add.reduceat(left, starts, axis=1).T
    with np.errstate(invalid="ignore"):
        moving = size > noise[:, None]
    out.n_moving[block.episodes] = np.add.reduceat(moving, starts, axis=1).T
    size[~moving | left] = np.nan
    block_order_stats(size, block, out.rest)


def _suspect_impulses(
    batch: EpisodeBatch, pooled: SmoothnessScales, own_steps: float, found: _Suspects
) -> NDArray[np.int64]:
    """Rows of the suspects that exceed ``own_steps`` x the episode's own motion without them.

    The episode's own 95th-percentile moving step is measured again with every suspect's two
    steps left out, and only where the suspects' steps are at most half of the moving steps:
    where out-and-backs are most of a dim's motion (dither, sensor noise, an oscillation
    sampled coarsely) they are how it moves, and the plain own scale stands.
    """
    if not found.rows:
        return np.zeros(0, dtype=np.int64)
    rows, dims = np.concatenate(found.rows), np.concatenate(found.dims)
    rest = finish_quantile(found.rest, OWN_STEP_QUANTILE)
    limit = _impulse_limits(pooled, own_steps, rest)
    rare = 2 * found.n_left <= found.n_moving
    episode = np.searchsorted(batch.offsets, rows, side="right") - 1
    hit = rare[episode, dims] & (np.concatenate(found.heights) > limit[episode, dims])
    return rows[hit]


def jerk_spikes(
    batch: EpisodeBatch,
    *,
    spike_magnitude: float,
    own_steps: float,
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
) -> JerkSpikes:
    """Isolated jerk outliers, counted as events, against the dataset and the episode itself.

    A step is over threshold when one of these holds:

    - **dataset and own jerk**: the jerk — Δ³x, or Δ²x of a delta/velocity command
      (:func:`_jerk_order`) — in *step units* (not divided by Δt³, so clock jitter cannot
      create spikes) exceeds :func:`jerk_thresholds` on some dim *and* ``spike_magnitude``
      x the episode's own median |jerk| there, *and* a level change of the episode's own
      95th-percentile moving step (2h for a step h). The first is a fixed multiple of a
      dataset-level scale (an order statistic over episodes), so a clean episode's flag
      probability per step does not depend on its length (unlike the seed's μ + 5σ of the
      episode's own jerk) nor on any single other episode; the second keeps an episode that
      simply moves a dim more than the reference has seen from reading its ordinary motion
      as spikes. A median is untouched by spikes on fewer than half of the steps (each spike
      touches 4 rows of Δ³), so an episode that is mostly spikes cannot hide them in its own
      scale.
    - **own motion**: a one-sample out-and-back (:func:`impulse_heights`) exceeds
      ``own_steps`` x the episode's 95th-percentile moving step on that dim (floored at one
      quantum; a clean out-and-back never exceeds the episode's largest step).
    - **own motion, suspects left out**: an out-and-back that nothing vouches for (above
      ``own_steps`` x both the dataset's fast step ``pooled.large_step`` and the episode's
      largest monotone step) exceeds ``own_steps`` x the episode's 95th-percentile moving step
      measured without every such suspect's two steps, where those are at most half the dim's
      moving steps (:func:`_suspect_impulses`). Three impulses on a dim that moves in 30
      steps are otherwise its own 95th percentile (SO-101 bimanual).

    An impulse of height h at step i gives Δ³ = h, −3h, 3h, −h at steps i..i+3 (Δ² = h,
    −2h, h at i..i+2); runs of over-threshold steps at most 2 apart merge into one event whose
    centre ``(start + stop − order) // 2`` is i (and the jump step for a level shift).

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    spike_magnitude : float
        Dataset criterion: multiple of the pooled jerk (claim ``smoothness.jerk_spike_rate``
        parameter ``spike_magnitude``).
    own_steps : float
        Own-motion criterion: multiple of the episode's 95th-percentile moving step (parameter
        ``impulse_own_steps``).
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Used to measure ``pooled`` when that is None.
    pooled : SmoothnessScales or None, default=None
        Pooled jerk scale; measured on ``batch`` when None (pass it in watch mode).

    Returns
    -------
    JerkSpikes

    Raises
    ------
    OptionError
        A threshold is not positive.

    References
    ----------
    Hogan & Sternad (2009), "Sensitivity of smoothness measures to movement duration,
    amplitude, and arrests", J. Motor Behavior 41(6) (jerk measures and length bias);
    Hampel (1974), JASA 69 (bounded influence of medians).
    """
    if not (spike_magnitude > 0 and own_steps > 0):
        raise OptionError(
            f"spike_magnitude and own_steps must be > 0; found {spike_magnitude}, {own_steps}"
        )
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    values = Column(batch, column)
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    order = _jerk_order(batch, column)
    own_jerk, own_step = _own_scales(batch, values, column, noise, order)
    with np.errstate(invalid="ignore", divide="ignore"):
        own_jerk = np.fmax(
            own_jerk, LEVEL_CHANGE_JERK_STEPS * np.nan_to_num(own_step) / spike_magnitude
        )
        dataset_scale = (
            jerk_thresholds(pooled, spike_magnitude=spike_magnitude)[None, :] / spike_magnitude
        )
        jerk_scale = np.fmax(dataset_scale, own_jerk).T  # (d, N): per step, its episode's column
    impulse_limit = _impulse_limits(pooled, own_steps, own_step).T
    dataset_vouch = _dataset_vouch(pooled, own_steps)
    found = _Suspects.empty(batch.n_episodes, values.n_dims)
    magnitude = np.empty(batch.n_steps)
    impulse = np.empty(batch.n_steps, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            jerk = _abs_jerk(_motion(rows, first, order), block.offsets)
            np.divide(
                jerk, np.repeat(jerk_scale[:, block.episodes], block.lengths, axis=1), out=jerk
            )
            magnitude[block.rows] = np.fmax.reduce(jerk, axis=0)  # NaN only if every dim is
            limit = np.repeat(impulse_limit[:, block.episodes], block.lengths, axis=1)
            impulse[block.rows] = _impulses(first, limit)
            _gather_suspects(first, block, pooled, own_steps, dataset_vouch, found)
    impulse[_suspect_impulses(batch, pooled, own_steps, found)] = True
    return _spike_events(batch, magnitude, impulse, spike_magnitude, order)


def _spike_events(
    batch: EpisodeBatch, magnitude: NDArray, impulse: NDArray, spike_magnitude: float, order: int
) -> JerkSpikes:
    """Merge over-threshold steps into events centred on the impulse step (see jerk_spikes)."""
    offsets = batch.offsets
    with np.errstate(invalid="ignore"):
        mask = (magnitude > spike_magnitude) | _shifted_or(impulse, batch.step_in_episode, order)
    events = _merge_events(boolean_runs(mask, offsets), max_gap_steps=2)
    lengths = batch.lengths
    centre = (events.start_step + events.stop_step - order) // 2
    centre = np.clip(centre, 0, lengths[events.episode_position] - 1)
    count = np.bincount(events.episode_position, minlength=batch.n_episodes).astype(np.int64)
    return JerkSpikes(
        rate=count / lengths,
        count=count,
        spikes=StepRanges(events.episode_position, centre, centre + 1),
        spike_rows=offsets[events.episode_position] + centre,
        jerk_magnitude=magnitude,
        threshold=float(spike_magnitude),
    )


# -- velocity discontinuities -----------------------------------------------------------------
@dataclass(frozen=True)
class VelocityDiscontinuities:
    """Steps where the step-unit velocity jumps.

    Attributes
    ----------
    rate : ndarray of shape (n_episodes,), float64
        Fraction of step pairs with a jump; NaN where an episode has no finite step pair.
    count : ndarray of shape (n_episodes,), int64
        Steps with a jump.
    ranges : StepRanges
        Maximal runs of jump steps.
    velocity_jump : ndarray of shape (n_steps,), float64
        ‖Δv‖ / pooled speed; NaN on the first 2 steps of an episode.
    threshold : float
    """

    rate: NDArray[np.float64]
    count: NDArray[np.int64]
    ranges: StepRanges
    velocity_jump: NDArray[np.float64]
    threshold: float


def velocity_discontinuities(
    batch: EpisodeBatch,
    *,
    jump_speed: float,
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
) -> VelocityDiscontinuities:
    """Rate of steps whose velocity changes by more than a pooled fast speed in one step.

    v_t = Δx_t / ``pooled.velocity_step`` per dim (x_t / velocity_step of a delta/velocity
    command, which is the velocity), jump_t = ‖v_t − v_{t−1}‖ / max(``pooled.speed``, the
    episode's own 95th-percentile ‖v‖) — the own term keeps an episode that moves faster
    than a small reference has seen (watch after 4 episodes) from reading as jumps;
    ``pooled.speed`` is the upper 75% bound of the median over episodes of each episode's
    95th percentile of ‖v‖, at least 1 (one typical step of one dimension). The
    velocity step is the bounded median step, so a dim that a few reference episodes barely
    move does not make its normal closures huge in step units. The seed's ‖Δv‖ > 0.2·max‖v‖ uses the
    episode's own maximum, which grows with episode length and is inflated by the very
    glitch it should find (one spike hides the others); on the shared clean datasets it
    flags 9–17% of steps. The pooled scale makes the per-step flag probability independent
    of episode length and of other faults in the same episode.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    jump_speed : float
        Jump threshold in units of ``pooled.speed`` (claim
        ``smoothness.velocity_discontinuity_rate`` parameter ``jump_speed``).
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Used to measure ``pooled`` when that is None.
    pooled : SmoothnessScales or None, default=None
        Pooled step and speed scales; measured on ``batch`` when None.

    Returns
    -------
    VelocityDiscontinuities

    References
    ----------
    Balasubramanian et al. (2015), J. NeuroEng. Rehabil. 12:112 (velocity-profile
    irregularity as a smoothness signature).
    """
    if not jump_speed > 0:
        raise OptionError(f"jump_speed must be > 0; found {jump_speed}")
    threshold = jump_speed
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    offsets = batch.offsets
    values = Column(batch, column)
    order = _jerk_order(batch, column)
    unit = pooled.step if pooled.velocity_step is None else pooled.velocity_step
    own_speed = batch_shared(batch).get(speed_key(column, unit))
    with np.errstate(invalid="ignore"):
        if own_speed is None:
            own_speed = _episode_speeds(batch, values, unit, order)
        scale = np.fmax(pooled.speed, np.nan_to_num(own_speed, nan=0.0))
        jump = np.empty(batch.n_steps)
        for block in values.blocks:
            rows = values.values(block)
            velocity = _motion(rows, step_diff_rows(rows, block.offsets), order) / unit[:, None]
            jump[block.rows] = np.sqrt(
                sum_of_squares(step_diff_rows(velocity, block.offsets))
            ) / np.repeat(scale[block.episodes], block.lengths)
    with np.errstate(invalid="ignore"):
        mask = jump > threshold
    count = segment_count(mask, offsets)
    n_pairs = segment_count(np.isfinite(jump), offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n_pairs > 0, count / np.maximum(n_pairs, 1), np.nan)
    return VelocityDiscontinuities(
        rate=rate,
        count=count,
        ranges=boolean_runs(mask, offsets),
        velocity_jump=jump,
        threshold=float(threshold),
    )
