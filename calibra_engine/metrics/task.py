"""Task structure: gripper contact and grasps, short/truncated episodes, idle start and end.

The gripper metrics live in :mod:`calibra_engine.metrics.gripper` and are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics._segments import (
    StepRanges,
    finite_or_nan,
    step_speed,
)
from calibra_engine.metrics.gripper import (
    GripperEvents,
    GripperScale,
    gripper_channel,
    gripper_events,
    gripper_scale,
)
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = [
    "STABLE_REFERENCE_EPISODES",
    "GripperEvents",
    "GripperScale",
    "IdleSegments",
    "Truncation",
    "episode_length_flags",
    "final_references",
    "final_speed",
    "final_steps",
    "gripper_channel",
    "gripper_events",
    "gripper_scale",
    "idle_segments",
    "truncated",
    "tukey_upper_fence",
]


# -- episode length and truncation ------------------------------------------------------------
STABLE_REFERENCE_EPISODES = 5  # from here a length fence's Q1 is not the shortest episode alone


def episode_length_flags(
    lengths: NDArray[np.integer],
) -> tuple[NDArray[np.bool_], float]:
    """Short episodes: length < Q1 − 1.5·IQR of the lengths (Tukey's lower fence).

    The IQR is floored at one step: lengths are integers, so a quartile spread below one
    step is below the measurement's resolution (fixed-horizon data would otherwise call a
    one-step-shorter episode short).

    Parameters
    ----------
    lengths : ndarray of shape (n_episodes,)
        Steps per episode.

    Returns
    -------
    short : ndarray of shape (n_episodes,), bool
    threshold : float
        The fence, in steps.

    References
    ----------
    Tukey (1977), Exploratory Data Analysis (1.5·IQR fences).
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    q1, q3 = np.percentile(lengths, [25, 75])
    threshold = float(q1 - 1.5 * max(q3 - q1, 1.0))
    return lengths < threshold, threshold


@dataclass(frozen=True)
class Truncation:
    """Truncated episodes: short and ending far from the typical final state.

    Attributes
    ----------
    truncated : ndarray of shape (n_episodes,), bool
    final_distance : ndarray of shape (n_episodes,), float64
        RMS over dims of (last step − reference final) / range; NaN if the last step is not
        finite.
    threshold : float or ndarray of shape (n_episodes,)
        Distance fence (Q3 + 1.5·IQR of all finite final distances, unless given).
    reference_final : ndarray of shape (d,) or (n_episodes, d)
        Per-dim median of the episodes' last steps (unless given).
    """

    truncated: NDArray[np.bool_]
    final_distance: NDArray[np.float64]
    threshold: float
    reference_final: NDArray[np.float64]


def truncated(
    batch: EpisodeBatch,
    *,
    short: NDArray[np.bool_],
    scales: DatasetScales | None = None,
    column: str = "action",
    reference_final: NDArray[np.float64] | None = None,
    distance_threshold: float | None = None,
) -> Truncation:
    """Flag short episodes whose last step is an outlier among final steps.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    short : ndarray of shape (n_episodes,), bool
        From :func:`episode_length_flags`.
    scales : DatasetScales or None, default=None
        Per-dim range scales; measured on ``batch`` when None.
    column : {"action", "state"}, default="action"
    reference_final : ndarray of shape (d,) or (n_episodes, d), or None, default=None
        Typical final step (one, or each episode's: its task's); the per-dim median of the
        last steps of ``batch`` when None.
    distance_threshold : float, ndarray of shape (n_episodes,), or None, default=None
        Fence on ``final_distance``; Q3 + 1.5·IQR of the finite final distances when None.
        Watch mode passes both from the dataset so far.

    Returns
    -------
    Truncation

    Raises
    ------
    SchemaError
        ``column`` is "state" and the batch has none, or ``short`` has the wrong shape.
    """
    if np.shape(short) != (batch.n_episodes,):
        raise SchemaError(f"short must have shape ({batch.n_episodes},); found {np.shape(short)}")
    scales = dataset_scales(batch) if scales is None else scales
    if column == "state" and (batch.state is None or scales.state_range is None):
        raise SchemaError("expected a state column for truncation; the batch has none")
    range_scale = scales.action_range if column == "action" else scales.state_range
    last = final_steps(batch, column)
    if reference_final is None:
        reference_final = _median_final(last)
    distance = _final_distance(last, reference_final, range_scale)
    if distance_threshold is None:
        distance_threshold = _distance_fence(distance)
    with np.errstate(invalid="ignore"):
        is_far = distance > distance_threshold
    return Truncation(
        np.asarray(short, bool) & is_far, distance, distance_threshold, reference_final
    )


def final_speed(
    batch: EpisodeBatch, *, scales: DatasetScales | None = None, n_steps: int = 5
) -> NDArray[np.float64]:
    """Mean speed over the last ``n_steps`` intervals of each episode, in typical steps.

    Speed is ‖Δa / scales.action_step‖ per interval. A demonstration that was completed
    usually ends at rest; a recording cut off mid-motion ends fast.

    Parameters
    ----------
    batch : EpisodeBatch
    scales : DatasetScales or None, default=None
        Measured on ``batch`` when None.
    n_steps : int, default=5
        Intervals averaged at the end of each episode (fewer in shorter episodes).

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN for one-step episodes or when no final interval is finite.
    """
    if n_steps < 1:
        raise OptionError(f"n_steps must be at least 1; found {n_steps}")
    scales = dataset_scales(batch) if scales is None else scales
    speed = step_speed(batch.action, batch.offsets, scales.action_step)
    finite = np.isfinite(speed)
    cumulative = np.concatenate([[0.0], np.cumsum(np.where(finite, speed, 0.0))])
    counted = np.concatenate([[0], np.cumsum(finite)])
    stop = batch.offsets[1:]
    start = np.maximum(batch.offsets[:-1] + 1, stop - n_steps)
    n_finite = counted[stop] - counted[start]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n_finite > 0, (cumulative[stop] - cumulative[start]) / n_finite, np.nan)


def tukey_upper_fence(values: NDArray[np.float64]) -> float:
    """Q3 + 1.5·IQR of the finite ``values`` (inf when there are none)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return float("inf")
    q1, q3 = np.percentile(finite, [25, 75])
    return float(q3 + 1.5 * (q3 - q1))


def final_steps(batch: EpisodeBatch, column: str = "action") -> NDArray[np.float64]:
    """Every episode's last step of ``column``, non-finite values as NaN: (n_episodes, d)."""
    values = batch.action if column == "action" else batch.state
    return finite_or_nan(values[batch.offsets[1:] - 1])


def final_references(
    last: NDArray[np.float64], range_scale: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """(reference final step, distance fence) of episodes whose last steps are ``last``."""
    reference = _median_final(last)
    return reference, _distance_fence(_final_distance(last, reference, range_scale))


def _median_final(last: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([_finite_median(last[:, d]) for d in range(last.shape[1])])


def _final_distance(
    last: NDArray[np.float64], reference: NDArray[np.float64], range_scale: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.sqrt(np.mean(((last - reference) / range_scale) ** 2, axis=1))


def _distance_fence(distance: NDArray[np.float64]) -> float:
    finite = distance[np.isfinite(distance)]
    q1, q3 = np.percentile(finite, [25, 75]) if finite.size else (np.nan, np.nan)
    return float(q3 + 1.5 * (q3 - q1))


def _finite_median(values: NDArray[np.float64]) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else np.nan


# -- idle start / end -------------------------------------------------------------------------
@dataclass(frozen=True)
class IdleSegments:
    """Idle steps at the start and end of each episode, and the trim suggestion.

    Attributes
    ----------
    idle_start_steps, idle_end_steps : ndarray of shape (n_episodes,), int64
        Steps before the first / after the last moving interval that can be trimmed (the
        step where motion starts / stops is kept). A never-moving episode has
        idle_start_steps = n_steps and idle_end_steps = 0.
    idle_start_s, idle_end_s : ndarray of shape (n_episodes,), float64
        The same in seconds (steps × nominal Δt).
    idle_start, idle_end : StepRanges
        Trim ranges (only episodes with a non-zero idle span).
    """

    idle_start_steps: NDArray[np.int64]
    idle_end_steps: NDArray[np.int64]
    idle_start_s: NDArray[np.float64]
    idle_end_s: NDArray[np.float64]
    idle_start: StepRanges
    idle_end: StepRanges


def idle_segments(
    batch: EpisodeBatch,
    *,
    speed_threshold: float,
    scales: DatasetScales | None = None,
    frozen: StepRanges | None = None,
) -> IdleSegments:
    """Idle (still) spans at the start and end of every episode.

    Interval k (between steps k−1 and k) is *moving* when ‖Δa_k / action_step‖ ≥
    ``speed_threshold``; non-finite intervals are not moving. Steps before the first moving
    interval's start step, and after the last moving interval's end step, are idle.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    scales : DatasetScales or None, default=None
        ``action_step`` and ``nominal_dt_s``; measured on ``batch`` when None.
    speed_threshold : float
        In units of the pooled median step (claim ``task.idle_rate`` parameter
        ``idle_speed_steps``). 1.0 means "slower than the dataset's typical moving step in
        every dimension at once"; on the shared real datasets it sits below the 5th
        percentile of moving teleop steps (G1: 4.3) and above sensor noise at rest.
    frozen : StepRanges or None, default=None
        Mid-episode frozen blocks (:func:`faults.frozen_blocks`). An idle span ends where
        the first (starts after the last) frozen block begins (ends): a block of exact
        repeats after the recording has started is a frozen stream, not an operator at rest,
        and is reported once, as ``frozen_block``.

    Returns
    -------
    IdleSegments

    Raises
    ------
    OptionError
        ``speed_threshold`` is negative.
    """
    if speed_threshold < 0:
        raise OptionError(f"speed_threshold must be ≥ 0; found {speed_threshold}")
    scales = dataset_scales(batch) if scales is None else scales
    offsets, lengths = batch.offsets, batch.lengths
    speed = step_speed(batch.action, offsets, scales.action_step)
    with np.errstate(invalid="ignore"):
        moving = speed >= speed_threshold
    step = batch.step_in_episode
    first = np.minimum.reduceat(np.where(moving, step, np.iinfo(np.int64).max), offsets[:-1])
    last = np.maximum.reduceat(np.where(moving, step, -1), offsets[:-1])
    never = last < 0
    idle_start = np.where(never, lengths, first - 1)
    idle_end = np.where(never, 0, lengths - 1 - last)
    if frozen is not None and frozen.episode_position.size:
        big = np.iinfo(np.int64).max
        first_frozen = np.full(batch.n_episodes, big)
        np.minimum.at(first_frozen, frozen.episode_position, frozen.start_step)
        last_frozen = np.zeros(batch.n_episodes, np.int64)
        np.maximum.at(last_frozen, frozen.episode_position, frozen.stop_step)
        has = first_frozen < big
        idle_start = np.where(has, np.minimum(idle_start, first_frozen), idle_start)
        idle_end = np.where(has, np.minimum(idle_end, lengths - last_frozen), idle_end)
    positions = np.arange(batch.n_episodes, dtype=np.int64)
    has_start, has_end = idle_start > 0, idle_end > 0
    return IdleSegments(
        idle_start_steps=idle_start,
        idle_end_steps=idle_end,
        idle_start_s=idle_start * scales.nominal_dt_s,
        idle_end_s=idle_end * scales.nominal_dt_s,
        idle_start=StepRanges(
            positions[has_start], np.zeros(has_start.sum(), np.int64), idle_start[has_start]
        ),
        idle_end=StepRanges(positions[has_end], (lengths - idle_end)[has_end], lengths[has_end]),
    )
