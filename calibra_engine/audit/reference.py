"""The reference an episode is judged against: dataset scales, fences and counts, measured once.

:func:`measure_reference` reads a batch (the whole dataset in memory, the streamed audit's
sample, watch's episodes so far); :func:`~calibra_engine.audit.episode_metrics.compute_episode_metrics`
scores episodes against it.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.background import SideBySide
from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics import faults, smoothness, task, tasks
from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics.scales import (
    DatasetScales,
    dataset_scales,
    nan_median_rows,
    reference_episodes,
)

__all__ = ["AuditReference", "measure_reference", "ranges_for", "with_length_fence"]


@dataclass(frozen=True)
class AuditReference:
    """What scoring one episode needs to know about its dataset.

    ``audit_batch`` measures it on the batch being audited; ``calibra watch`` measures it on
    the dataset recorded so far and scores each new episode against it, so a per-episode
    verdict never depends on dataset-level statistics of that single episode.
    """

    scales: DatasetScales
    smoothness: smoothness.SmoothnessScales
    gripper: task.GripperScale | None
    length_fences: tasks.LengthFences
    reference_final: NDArray[np.float64]
    final_distance_threshold: float
    moving_rate: NDArray[np.float64]
    dataset_dead: NDArray[np.bool_]
    n_episodes: int
    final_speed_threshold: float = float("inf")
    n_moving: NDArray[np.int64] | None = None
    n_eligible: NDArray[np.int64] | None = None
    measured_on: int = 0
    typical_episode_range: NDArray[np.float64] | None = None
    episode_ranges: NDArray[np.float64] | None = None  # (n_episodes, d) of the measured batch
    motion_scales: DatasetScales | None = None  # of commanded_motion(batch); None: ``scales``
    task_motion: tasks.TaskMotion | None = None  # dead-dimension counts per task of its own
    task_finals: tasks.TaskFinals | None = None  # truncation's end states per task of its own

    @property
    def trajectory_scales(self) -> DatasetScales:
        """The scales of the commanded trajectory: ``motion_scales``, else ``scales``."""
        return self.scales if self.motion_scales is None else self.motion_scales

    @property
    def static_dims(self) -> NDArray[np.bool_]:
        """Action dims that never change beyond float32 rounding in the reference, (d,)."""
        static = self.scales.action_static
        return np.zeros(self.scales.action_step.shape, bool) if static is None else static


def with_length_fence(
    reference: AuditReference,
    lengths: NDArray[np.int64],
    task_index: NDArray[np.int64] | None = None,
) -> AuditReference:
    """``reference`` with its length fences measured on ``lengths`` (and their tasks).

    The full audit's fences are measured on every episode, the judged one included; the
    drivers whose reference comes from a sample (streamed: every episode's length and task
    is in the source's index) or from earlier episodes (watch: the lengths so far and the
    new batch) measure them on those lengths, which costs nothing more than the lengths.
    """
    fences = tasks.length_fences(np.asarray(lengths, dtype=np.int64), task_index)
    return replace(reference, length_fences=fences)


def _episode_ranges(batch: EpisodeBatch) -> NDArray[np.float64]:
    """(n_episodes, d): max − min of each action dim per episode, NaN-aware."""
    high, low, _ = segment_extent(batch.action, batch.offsets)
    return high - low


def _moves(ranges: NDArray[np.float64], scales: DatasetScales) -> NDArray[np.bool_]:
    """(n_episodes, d): the dim changes beyond the noise floor within the episode."""
    with np.errstate(invalid="ignore"):
        return ranges > scales.noise("action", ranges.shape[1])


def ranges_for(batch: EpisodeBatch, ref: AuditReference) -> NDArray[np.float64]:
    """``_episode_ranges(batch)``, taken from ``ref`` when it was measured on this batch."""
    kept = ref.episode_ranges
    shape = (batch.n_episodes, batch.action.shape[1])
    if ref.measured_on == id(batch.action) and kept is not None and kept.shape == shape:
        return kept
    return _episode_ranges(batch)


def measure_reference(batch: EpisodeBatch, scales: DatasetScales | None = None) -> AuditReference:
    """Measure the :class:`AuditReference` of ``batch`` (given its ``dataset_scales``, if known).

    Scales that are medians of per-episode statistics (step, quantum, jerk, speed) read the
    evenly spaced :func:`~calibra_engine.metrics.scales.reference_episodes` (every episode up
    to 2,000); everything else (noise floors, static dims, ranges, fences, dead dims) reads
    every episode.

    Every scale is a median over per-episode statistics or a quartile fence (bounded
    influence of any one episode); see docs/metrics.md, "Scales".

    The smoothness scales and the final-speed fence are those of the trajectory the actions
    command (:func:`~calibra_engine.metrics.smoothness.commanded_motion`: delta and
    velocity commands are summed up), with its own dataset scales (``motion_scales``).
    """
    scales = dataset_scales(batch) if scales is None else scales
    motion = smoothness.commanded_motion(batch)
    motion_scales = scales if motion is batch else dataset_scales(motion)
    picks = reference_episodes(batch.n_episodes)  # the median scales' episodes (all <= 2,000)
    sample = motion if picks is None else motion.select(picks)
    with SideBySide() as side:  # the smoothness scales on the other core
        smoothing = side.start(smoothness.smoothness_scales, sample, scales=motion_scales)
        return _reference(batch, scales, smoothing, motion, motion_scales)


def _reference(
    batch: EpisodeBatch,
    scales: DatasetScales,
    smoothing: Future[smoothness.SmoothnessScales],
    motion: EpisodeBatch,
    motion_scales: DatasetScales,
) -> AuditReference:
    """:func:`measure_reference` given the scales, with the smoothness scales on their way.

    ``motion`` is the commanded trajectory (``batch`` itself for position targets) and
    ``motion_scales`` its scales (``scales`` then).
    """
    gripper_values, _ = task.gripper_channel(batch)
    fences = tasks.length_fences(batch.lengths, batch.task_index)
    everything_short = np.ones(batch.n_episodes, dtype=bool)
    truncation = task.truncated(batch, short=everything_short, scales=scales)
    dead = faults.dead_dimensions(batch, moving_rate_min=1.0, min_episodes=2, scales=scales)
    # measured once, by dead_dimensions (high - low == max + (-min) bit for bit); _dead
    # reuses it when scoring this batch
    ranges = dead.episode_range if dead.episode_range is not None else _episode_ranges(batch)
    moves = _moves(ranges, scales)
    eligible = moves | dead.is_constant
    n_moving, n_eligible = moves.sum(axis=0), eligible.sum(axis=0)
    task_motion = tasks.task_motion(batch.task_index, moves, eligible)
    typical = nan_median_rows(np.where(moves, ranges, np.nan))
    final_speed = task.final_speed(motion, scales=motion_scales)
    final_speed_threshold = task.tukey_upper_fence(final_speed)
    task_finals = tasks.task_finals(
        task.final_steps(batch), final_speed, scales.action_range, batch.task_index
    )
    return AuditReference(
        scales=scales,
        smoothness=smoothing.result(),
        gripper=None if gripper_values is None else task.gripper_scale(gripper_values),
        length_fences=fences,
        reference_final=truncation.reference_final,
        final_distance_threshold=truncation.threshold,
        moving_rate=dead.moving_rate,
        dataset_dead=dead.dataset_dead,
        n_episodes=batch.n_episodes,
        final_speed_threshold=final_speed_threshold,
        n_moving=n_moving,
        n_eligible=n_eligible,
        measured_on=id(batch.action),
        typical_episode_range=typical,
        episode_ranges=ranges,
        motion_scales=motion_scales,
        task_motion=task_motion,
        task_finals=task_finals,
    )
