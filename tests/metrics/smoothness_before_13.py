"""Whole-column copy of metrics/smoothness.py before the #13 speed work (main 4de6545), docstrings cut.

Only ``tests/metrics/test_fast_smoothness.py`` imports it, to check that the blocked kernels
give the same values. A deliberate rule change replaces this copy (or that test) with it:
the #11 rules (jerk over moving steps, upper confidence bounds of the medians, suspects left
out of the own-motion impulse scale, velocity in ``velocity_step`` units, delta/velocity
commands differenced once less) are written here column-wise, as the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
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
    episode_quantile,
    moving_steps,
    nan_median_rows,
    quantile_sample,
)

JERK_QUANTILE = 0.9
SPEED_QUANTILE = 0.95
OWN_JERK_QUANTILE = 0.5
OWN_STEP_QUANTILE = 0.95
DITHER_JERK_QUANTA = 8.0
LEVEL_CHANGE_JERK_STEPS = 2.0
DITHER_IMPULSE_QUANTA = 1.0
VELOCITY_CONTROLS = ("delta", "velocity")


@dataclass(frozen=True)
class SmoothnessScales:
    step: NDArray[np.float64]
    jerk: NDArray[np.float64]
    speed: float
    resolution: NDArray[np.float64] | None = None
    noise: NDArray[np.float64] | None = None
    large_step: NDArray[np.float64] | None = None
    velocity_step: NDArray[np.float64] | None = None
    episode_large_steps: NDArray[np.float64] | None = None


def _values(batch: EpisodeBatch, column: str) -> NDArray[np.float64]:
    if column == "action":
        values = batch.action
    elif column == "state" and batch.state is not None:
        values = batch.state
    elif column in batch.extras:
        values = batch.extras[column]
    else:
        found = ["action", *(["state"] if batch.state is not None else []), *batch.extras]
        raise SchemaError(f"expected a per-step column '{column}'; found {found}")
    values = values.astype(np.float64)
    values[~np.isfinite(values)] = np.nan
    return values


def _column_scales(
    batch: EpisodeBatch, column: str, scales: DatasetScales
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if column == "action":
        return (scales.action_step, scales.action_range)
    if column == "state" and scales.state_step is not None and (scales.state_range is not None):
        return (scales.state_step, scales.state_range)
    n_dims = _values(batch, column).shape[1]
    return (np.ones(n_dims), np.ones(n_dims))


def _finite_quantile(values: NDArray[np.float64], quantile: float) -> float:
    values = quantile_sample(values)
    finite = values[np.isfinite(values)]
    return float(np.quantile(finite, quantile)) if finite.size else np.nan


def _third_difference(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray:
    return step_diff(step_diff(step_diff(values, offsets), offsets), offsets)


def _order(batch: EpisodeBatch, column: str) -> int:
    return 2 if column == "action" and batch.source.control in VELOCITY_CONTROLS else 3


def _motion(values, offsets, order):
    return step_diff(values, offsets) if order == 3 else values


def _jerk(values, offsets, order):
    motion = _motion(values, offsets, order)
    return np.abs(step_diff(step_diff(motion, offsets), offsets))


def _moving_jerk(jerk, motion, noise, step_in_episode):
    with np.errstate(invalid="ignore"):
        moving = np.abs(motion) > noise
    spanned = moving.copy()
    for k in (1, 2):
        spanned[k:] |= moving[:-k] & (step_in_episode[k:] >= k)[:, None]
    out = jerk.copy()
    out[~spanned] = np.nan
    return out


def smoothness_scales(
    batch: EpisodeBatch, *, column: str = "action", scales: DatasetScales | None = None
) -> SmoothnessScales:
    scales = dataset_scales(batch) if scales is None else scales
    step, _ = _column_scales(batch, column, scales)
    values = _values(batch, column)
    n_dims = values.shape[1]
    offsets = batch.offsets
    order = _order(batch, column)
    noise = scales.noise(column, n_dims)
    resolution = scales.resolution(column, n_dims)
    motion = _motion(values, offsets, order)
    jerk_all = _jerk(values, offsets, order)
    moving_jerk = _moving_jerk(jerk_all, motion, noise, batch.step_in_episode)
    with np.errstate(all="ignore"):
        per_episode = episode_quantile(moving_jerk, offsets, JERK_QUANTILE)
        never = ~np.isfinite(moving_jerk)
        counts = np.add.reduceat((~never).astype(np.int64), offsets[:-1], axis=0)
        has_jerk = np.add.reduceat(np.isfinite(jerk_all).astype(np.int64), offsets[:-1], axis=0)
        per_episode = np.where((counts == 0) & (has_jerk > 0), 0.0, per_episode)
        jerk = median_upper_bound(per_episode)
        own_step = episode_quantile(
            moving_steps(values, offsets, noise), offsets, OWN_STEP_QUANTILE
        )
        if order == 2:  # the command is the step: |x| beyond rounding
            commanded = np.where(np.abs(motion) > noise, np.abs(motion), np.nan)
        else:
            commanded = moving_steps(values, offsets, noise)
        typical = episode_quantile(commanded, offsets, 0.5)
        floor = step if order == 3 else resolution
        bound = np.nan_to_num(median_upper_bound(typical), nan=0.0)
        velocity_step = np.where(np.isfinite(step), np.fmax(bound, floor), np.inf)
        speed = np.sqrt(np.sum((motion / velocity_step) ** 2, axis=1))
        per_episode_speed = episode_quantile(speed[:, None], offsets, SPEED_QUANTILE)
        speed_scale = float(median_upper_bound(per_episode_speed)[0])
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


def _derivative(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    dt_s = step_diff(time_s, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        dt_s = np.where(dt_s > 0, dt_s, np.nan)
        rate = step_diff(values, offsets) / dt_s[:, None]
    return (rate, time_s - 0.5 * dt_s, dt_s)


def ldlj_segments(
    values: NDArray[np.float64], timestamp_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    time_s = timestamp_s
    velocity, velocity_s, dt_s = _derivative(values, time_s, offsets)
    acceleration, acceleration_s, _ = _derivative(velocity, velocity_s, offsets)
    jerk, _, jerk_dt_s = _derivative(acceleration, acceleration_s, offsets)
    speed = np.sqrt(np.sum(velocity**2, axis=1))
    jerk_sq = np.sum(jerk**2, axis=1) * jerk_dt_s
    peak_speed = segment_max(speed, offsets)
    integral = segment_sum(jerk_sq, offsets)
    n_jerk = segment_count(np.isfinite(jerk_sq), offsets)
    n_dt = segment_count(np.isfinite(dt_s), offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        duration_s = np.diff(offsets) * segment_sum(dt_s, offsets) / n_dt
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
    if window_s is not None:
        return ldlj_windowed(batch, column=column, scales=scales, window_s=window_s)
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    values = _values(batch, column) / range_scale
    return ldlj_segments(values, batch.timestamp_s, batch.offsets)


def ldlj_windowed(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float = 2.0,
) -> NDArray[np.float64]:
    if not window_s > 0:
        raise OptionError(f"window_s must be > 0 seconds; found {window_s}")
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    window_steps = max(round(window_s / scales.nominal_dt_s), 4)
    lengths = batch.lengths
    n_windows = np.maximum(lengths // window_steps, 1)
    last_window = np.repeat(n_windows - 1, lengths)
    window = np.minimum(batch.step_in_episode // window_steps, last_window)
    first_window_row = np.repeat(np.cumsum(n_windows) - n_windows, lengths)
    window_lengths = np.bincount(first_window_row + window, minlength=int(n_windows.sum()))
    values = _values(batch, column) / range_scale
    per_window = ldlj_segments(values, batch.timestamp_s, offsets_from_lengths(window_lengths))
    return segment_median(per_window, offsets_from_lengths(n_windows))


@dataclass(frozen=True)
class JerkSpikes:
    rate: NDArray[np.float64]
    count: NDArray[np.int64]
    spikes: StepRanges
    spike_rows: NDArray[np.int64]
    jerk_magnitude: NDArray[np.float64]
    threshold: float


def _merge_events(runs: StepRanges, *, max_gap_steps: int) -> StepRanges:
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
    resolution = np.zeros_like(pooled.step) if pooled.resolution is None else pooled.resolution
    return np.fmax(
        np.fmax(spike_magnitude * pooled.jerk, DITHER_JERK_QUANTA * resolution),
        LEVEL_CHANGE_JERK_STEPS * pooled.step,
    )


def _shifted_or(mask: NDArray[np.bool_], step_in_episode: NDArray, span: int) -> NDArray:
    out = mask.copy()
    for k in range(1, span + 1):
        out[k:] |= mask[:-k] & (step_in_episode[k:] >= k)
    return out


def impulse_heights(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray:
    back = step_diff(values, offsets)
    height = np.empty_like(back)
    height[-1:] = np.nan
    if back.shape[0] > 1:
        inner = height[:-1]
        with np.errstate(invalid="ignore"):
            np.multiply(back[:-1], back[1:], out=inner)
            reverses = inner < 0
            size = np.abs(back)
            np.fmin(size[:-1], size[1:], out=inner)
        del size
        np.copyto(inner, 0.0, where=~reverses)
        missing = np.isnan(back)
        inner[missing[:-1] | missing[1:]] = np.nan
    return height


def _others_large_step(pooled: SmoothnessScales, own_step: NDArray) -> NDArray[np.float64]:
    """(N, d) median of the reference's fast steps with one equal to the episode's left out."""
    if pooled.episode_large_steps is None:
        return np.broadcast_to(pooled.large_step, own_step.shape)
    out = np.empty(own_step.shape)
    for j in range(own_step.shape[1]):
        column = [v for v in pooled.episode_large_steps[:, j].tolist() if np.isfinite(v)]
        for e in range(own_step.shape[0]):
            rest = list(column)
            if len(rest) >= 2 and own_step[e, j] in rest:
                rest.remove(own_step[e, j])
            out[e, j] = np.median(rest) if rest else np.nan
    return out


def _own_impulses(
    values: NDArray[np.float64],
    batch: EpisodeBatch,
    pooled: SmoothnessScales,
    own_steps: float,
    own_step: NDArray[np.float64],
) -> NDArray[np.bool_]:
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    resolution = np.zeros_like(pooled.step) if pooled.resolution is None else pooled.resolution
    offsets, lengths = batch.offsets, batch.lengths
    height = impulse_heights(values, offsets)
    floor = np.fmax(DITHER_IMPULSE_QUANTA * resolution, noise)
    moving_dim = np.isfinite(pooled.step)

    def limit(scale):
        scale = np.where(moving_dim, np.fmax(np.nan_to_num(scale, nan=0.0), floor), np.inf)
        return own_steps * np.repeat(scale, lengths, axis=0)

    with np.errstate(invalid="ignore"):
        above = height > limit(own_step)
    if pooled.large_step is None:
        return above.any(axis=1)
    first = step_diff(values, offsets)
    monotone = np.nan_to_num(monotone_steps(first.T, noise).T, nan=0.0)
    monotone = np.maximum.reduceat(monotone, offsets[:-1], axis=0)
    vouch = np.fmax(monotone, np.nan_to_num(_others_large_step(pooled, own_step), nan=0.0))
    with np.errstate(invalid="ignore"):
        suspect = height > limit(vouch)
    left = left_out_steps(suspect.T).T
    steps = moving_steps(values, offsets, noise)
    n_moving = segment_count(np.isfinite(steps), offsets)
    n_left = segment_count(left, offsets)
    steps[left] = np.nan
    with np.errstate(all="ignore"):
        rest = episode_quantile(steps, offsets, OWN_STEP_QUANTILE)
    rare = np.repeat(2 * n_left <= n_moving, lengths, axis=0)
    with np.errstate(invalid="ignore"):
        above |= suspect & rare & (height > limit(rest))
    return above.any(axis=1)


def jerk_spikes(
    batch: EpisodeBatch,
    *,
    spike_magnitude: float,
    own_steps: float,
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
) -> JerkSpikes:
    if not (spike_magnitude > 0 and own_steps > 0):
        raise OptionError(
            f"spike_magnitude and own_steps must be > 0; found {spike_magnitude}, {own_steps}"
        )
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    offsets = batch.offsets
    values = _values(batch, column)
    order = _order(batch, column)
    third = _jerk(values, offsets, order)
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    with np.errstate(invalid="ignore", divide="ignore"):
        own_jerk = np.nan_to_num(episode_quantile(third, offsets, OWN_JERK_QUANTILE), nan=0.0)
        own_step = episode_quantile(
            moving_steps(values, offsets, noise), offsets, OWN_STEP_QUANTILE
        )
        own = np.fmax(own_jerk, LEVEL_CHANGE_JERK_STEPS * np.nan_to_num(own_step) / spike_magnitude)
        jerk_scale = np.fmax(
            jerk_thresholds(pooled, spike_magnitude=spike_magnitude)[None, :] / spike_magnitude,
            np.repeat(own, batch.lengths, axis=0),
        )
        third = third / jerk_scale
    magnitude = np.fmax.reduce(third, axis=1)
    own = _own_impulses(values, batch, pooled, own_steps, own_step)
    with np.errstate(invalid="ignore"):
        mask = (magnitude > spike_magnitude) | _shifted_or(own, batch.step_in_episode, order)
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


@dataclass(frozen=True)
class VelocityDiscontinuities:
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
    if not jump_speed > 0:
        raise OptionError(f"jump_speed must be > 0; found {jump_speed}")
    threshold = jump_speed
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    offsets = batch.offsets
    unit = pooled.step if pooled.velocity_step is None else pooled.velocity_step
    velocity = _motion(_values(batch, column), offsets, _order(batch, column)) / unit
    with np.errstate(invalid="ignore"):
        speed = np.sqrt(np.sum(velocity**2, axis=1))
    own_speed = episode_quantile(speed[:, None], offsets, SPEED_QUANTILE)[:, 0]
    scale = np.fmax(pooled.speed, np.nan_to_num(own_speed, nan=0.0))
    jump = np.sqrt(np.sum(step_diff(velocity, offsets) ** 2, axis=1)) / np.repeat(
        scale, batch.lengths
    )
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
