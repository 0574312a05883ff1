"""Jerk-spike building blocks: the result type, dataset thresholds, event merging and out-and-back impulses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics._segments import (
    StepRanges,
    step_diff,
)
from calibra_engine.metrics.smoothness.scales import (
    DITHER_IMPULSE_QUANTA,
    DITHER_JERK_QUANTA,
    LEVEL_CHANGE_JERK_STEPS,
    SmoothnessScales,
)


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
    return _reversing_above(back, limit).any(axis=0)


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


def _reversing_above(back: NDArray[np.float64], limit: NDArray) -> NDArray[np.bool_]:
    """Out-and-back height above ``limit`` at each step and dim, (d, n), from (d, n) Δx rows."""
    out = np.zeros(back.shape, dtype=bool)
    if back.shape[1] > 1:
        with np.errstate(invalid="ignore"):
            big = np.abs(back) > limit  # False where missing, as a NaN height
            hit = back[:, :-1] * back[:, 1:] < 0  # the step in and the step out reverse
        hit &= big[:, :-1]
        hit &= big[:, 1:]
        out[:, :-1] = hit
    return out
