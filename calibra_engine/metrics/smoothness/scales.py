"""Dataset smoothness scales: the per-dimension jerk, speed and step units every smoothness rule divides by."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._blocks import (
    Block,
    OrderStats,
    block_order_stats,
    finish_quantile,
    step_diff_rows,
)
from calibra_engine.metrics._columns import (
    Column,
    batch_shared,
    moving_step_key,
    remembered,
    share_step_speed,
    speed_key,
    speed_rows,
    stored_column,
)
from calibra_engine.metrics._segments import memo
from calibra_engine.metrics.impulses import median_upper_bound
from calibra_engine.metrics.scales import (
    OWN_STEP_QUANTILE,
    DatasetScales,
    dataset_scales,
    nan_median_rows,
)

JERK_QUANTILE = 0.90  # per-episode jerk scale: bulk of |Δ³a|, robust to <~2% spike-affected steps
SPEED_QUANTILE = 0.95  # per-episode speed scale: a "fast" step of the episode
OWN_JERK_QUANTILE = 0.50  # an episode's own jerk: median |Δ³|, robust to spikes on < 50% of rows
DITHER_JERK_QUANTA = 8.0  # |Δ³| of a one-quantum dither is <= 4 quanta; 8 allows two quanta
JERK_ORDER = 3  # differences in a jerk: Δ³x of positions (commands: metrics.smoothness.motion)
LEVEL_CHANGE_JERK_STEPS = 2.0  # |Δ³| of a level change of h is 2h: one typical step is motion
DITHER_IMPULSE_QUANTA = 1.0  # an out-and-back of one quantum is dither, never an impulse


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
        percentile of the jerk |Δ³x| over the steps where the dim moves (an episode holding
        the dim still counts 0); column units.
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
        fast step of the dataset. None: unknown (the suspects rule of :func:`jerk_spikes`
        abstains).
    episode_large_steps : ndarray of shape (n_reference, d) or None
        Those per-episode 95th-percentile moving steps, each column sorted ascending (NaN
        last). An episode's out-and-backs are vouched for by the median of the *other*
        episodes' (:func:`~calibra_engine.metrics.impulses.median_of_others`). None: by
        ``large_step``.
    velocity_step : ndarray of shape (d,) or None
        The unit velocities are measured in: the upper 75% bound of the median over episodes
        of each episode's median moving |Δx|, at least ``step``; +inf on static dims.
        None: ``step``.
    """

    step: NDArray[np.float64]
    jerk: NDArray[np.float64]
    speed: float
    resolution: NDArray[np.float64] | None = None
    noise: NDArray[np.float64] | None = None
    large_step: NDArray[np.float64] | None = None
    velocity_step: NDArray[np.float64] | None = None
    episode_large_steps: NDArray[np.float64] | None = None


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


def _abs_jerk(first: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """|Δ²| of the steps ``first`` = Δx (|Δ³x|), (d, n_rows)."""
    third = step_diff_rows(step_diff_rows(first, offsets), offsets)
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


def _velocity_step(step: NDArray[np.float64], per_episode: NDArray) -> NDArray[np.float64]:
    bound = np.nan_to_num(median_upper_bound(per_episode), nan=0.0)
    return np.where(np.isfinite(step), np.fmax(bound, step), np.inf)


def _beyond(size: NDArray[np.float64], noise: NDArray[np.float64]) -> NDArray[np.float64]:
    """``size`` (d, n) where it exceeds ``noise`` (as scales.moving_steps), else NaN; in place."""
    with np.errstate(invalid="ignore"):
        size[~(size > noise[:, None])] = np.nan
    return size


def _episode_speeds(
    batch: EpisodeBatch, values: Column, unit: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N,) each episode's 95th percentile of ‖Δx / unit‖."""
    speed_stats = OrderStats.empty(batch.n_episodes, 1, (SPEED_QUANTILE,))
    with np.errstate(all="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            block_order_stats(speed_rows(first, unit)[None, :], block, speed_stats)
    return finish_quantile(speed_stats, SPEED_QUANTILE)[:, 0]


def _remembered_steps(
    stored: NDArray, offsets: NDArray[np.int64], noise: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Each episode's median and p95 moving |Δx| (N, d) if already measured, else None.

    ``scales.dataset_scales`` remembers them (same bits as :func:`finish_quantile` of these
    steps) when it measures every episode of ``stored``.
    """
    median = remembered(stored, moving_step_key(offsets, noise, 0.5))
    fast = remembered(stored, moving_step_key(offsets, noise, OWN_STEP_QUANTILE))
    return None if median is None or fast is None else (median, fast)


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
    noise = scales.noise(column, n_dims)
    resolution = scales.resolution(column, n_dims)
    jerk_stats = OrderStats.empty(n_episodes, n_dims, (JERK_QUANTILE,))
    own_stats = OrderStats.empty(n_episodes, n_dims, (OWN_JERK_QUANTILE,))
    # the reference scales sorted the same moving steps (every episode measured): read them
    known_steps = _remembered_steps(values.stored, batch.offsets, noise)
    step_stats = OrderStats.empty(n_episodes, n_dims, (0.5, OWN_STEP_QUANTILE))
    step_speed = np.empty(batch.n_steps)  # ‖Δx / step‖: final speed and idle spans read it
    with np.errstate(all="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            step_speed[block.rows] = speed_rows(first, step)
            jerk = _abs_jerk(first, block.offsets)
            block_order_stats(jerk, block, own_stats, values.third_counts(block))
            block_order_stats(_moving_jerk(jerk, first, noise, block), block, jerk_stats)
            if known_steps is None:
                block_order_stats(_beyond(np.abs(first, out=first), noise), block, step_stats)
        share_step_speed(values.stored, batch.offsets, step, step_speed)
        per_episode_jerk = _still_as_zero(
            finish_quantile(jerk_stats, JERK_QUANTILE), jerk_stats, own_stats
        )
        jerk = median_upper_bound(per_episode_jerk)
        if known_steps is None:
            own_step = finish_quantile(step_stats, OWN_STEP_QUANTILE)
            median_step = finish_quantile(step_stats, 0.5)
        else:
            median_step, own_step = known_steps
        velocity_step = _velocity_step(step, median_step)
        per_episode_speed = _episode_speeds(batch, values, velocity_step)
        speed_scale = float(median_upper_bound(per_episode_speed[:, None])[0])
    shared = batch_shared(batch)
    shared[("own_jerk", column)] = finish_quantile(own_stats, OWN_JERK_QUANTILE)
    shared[speed_key(column, velocity_step)] = per_episode_speed
    if known_steps is None:
        own_step.flags.writeable = False  # the p95 moving step jerk_spikes reads (same bits)
        key = moving_step_key(batch.offsets, noise, OWN_STEP_QUANTILE)
        memo(values.stored, key, lambda: own_step)
    return SmoothnessScales(
        step=np.asarray(step, np.float64),
        jerk=np.nan_to_num(jerk, nan=0.0),
        speed=max(speed_scale, 1.0) if np.isfinite(speed_scale) else 1.0,
        resolution=resolution,
        noise=noise,
        large_step=nan_median_rows(own_step),
        velocity_step=velocity_step,
        episode_large_steps=np.sort(own_step, axis=0),
    )
