"""Per-episode metric table: every kernel run once over all episodes against one reference."""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.background import SideBySide
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.metrics import faults, smoothness, task, temporal
from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.metrics.scales import (
    DEAD_MIN_RANGE_QUANTA,
    DatasetScales,
    dataset_scales,
    nan_median_rows,
    reference_episodes,
)

__all__ = [
    "AuditReference",
    "EpisodeMetrics",
    "TaskMotion",
    "compute_episode_metrics",
    "measure_reference",
    "with_length_fence",
]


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
    length_fences: task.LengthFences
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
    task_motion: TaskMotion | None = None  # dead-dimension counts per task of its own

    @property
    def trajectory_scales(self) -> DatasetScales:
        """The scales of the commanded trajectory: ``motion_scales``, else ``scales``."""
        return self.scales if self.motion_scales is None else self.motion_scales

    @property
    def static_dims(self) -> NDArray[np.bool_]:
        """Action dims that never change beyond float32 rounding in the reference, (d,)."""
        static = self.scales.action_static
        return np.zeros(self.scales.action_step.shape, bool) if static is None else static


@dataclass(frozen=True)
class TaskMotion:
    """Dead-dimension counts of each task that is a reference of its own (``task.own_tasks``).

    A task that never uses a dim (a one-arm task in a bimanual dataset) is judged by the
    episodes of its own task: there the dim does not move in the others either.

    Attributes
    ----------
    tasks : ndarray of shape (k,), int64
    n_moving, n_eligible : ndarray of shape (k, d), int64
        Per task, the episodes where each action dim moves, and where it moves or is
        measurably constant (the pooled ``AuditReference.n_moving`` / ``n_eligible``).
    """

    tasks: NDArray[np.int64]
    n_moving: NDArray[np.int64]
    n_eligible: NDArray[np.int64]


def _task_motion(
    batch: EpisodeBatch, moves: NDArray[np.bool_], eligible: NDArray[np.bool_]
) -> TaskMotion | None:
    tasks = task.own_tasks(batch.task_index)
    if not tasks.size:
        return None
    row = task.task_rows(tasks, batch.task_index, batch.n_episodes)
    n_moving = np.zeros((tasks.size, moves.shape[1]), np.int64)
    n_eligible = np.zeros((tasks.size, moves.shape[1]), np.int64)
    own = row >= 0
    np.add.at(n_moving, row[own], moves[own])
    np.add.at(n_eligible, row[own], eligible[own])
    return TaskMotion(tasks, n_moving, n_eligible)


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
    fences = task.length_fences(np.asarray(lengths, dtype=np.int64), task_index)
    return replace(reference, length_fences=fences)


def _episode_ranges(batch: EpisodeBatch) -> NDArray[np.float64]:
    """(n_episodes, d): max − min of each action dim per episode, NaN-aware."""
    high, low, _ = segment_extent(batch.action, batch.offsets)
    return high - low


def _moves(ranges: NDArray[np.float64], scales: DatasetScales) -> NDArray[np.bool_]:
    """(n_episodes, d): the dim changes beyond the noise floor within the episode."""
    with np.errstate(invalid="ignore"):
        return ranges > scales.noise("action", ranges.shape[1])


def _ranges_for(batch: EpisodeBatch, ref: AuditReference) -> NDArray[np.float64]:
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
    fences = task.length_fences(batch.lengths, batch.task_index)
    everything_short = np.ones(batch.n_episodes, dtype=bool)
    truncation = task.truncated(batch, short=everything_short, scales=scales)
    dead = faults.dead_dimensions(batch, moving_rate_min=1.0, min_episodes=2, scales=scales)
    # measured once, by dead_dimensions (high - low == max + (-min) bit for bit); _dead
    # reuses it when scoring this batch
    ranges = dead.episode_range if dead.episode_range is not None else _episode_ranges(batch)
    moves = _moves(ranges, scales)
    n_moving, n_eligible = moves.sum(axis=0), (moves | dead.is_constant).sum(axis=0)
    task_motion = _task_motion(batch, moves, moves | dead.is_constant)
    typical = nan_median_rows(np.where(moves, ranges, np.nan))
    final_speed = task.final_speed(motion, scales=motion_scales)
    final_speed_threshold = task.tukey_upper_fence(final_speed)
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
    )


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode values (``values[name]`` has shape (n_episodes,)) and flagged step ranges.

    ``ranges[kind]`` holds the step ranges behind a flag kind (spike steps, gaps, frozen
    blocks...); ``duplicate_of`` is -1 everywhere (kept for metric lines that arrive
    measured; the drivers' duplicate groups live in :mod:`calibra_engine.audit.scoring`).
    """

    values: dict[str, NDArray[np.float64]]
    ranges: dict[str, StepRanges]
    duplicate_of: NDArray[np.int64]
    dead_dims: NDArray[np.bool_]


def _temporal(
    batch: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics, claims: ClaimSet
) -> None:
    dropout_factor = claims.parameter("n_missing_steps", "dropout_factor")
    t = temporal.temporal_metrics(batch, scales=ref.scales, dropout_factor=dropout_factor)
    out.values.update(
        jitter_cv=t.jitter_cv,
        dropout_rate=t.dropout_rate,
        n_missing_steps=t.n_missing_steps.astype(np.float64),
        n_non_monotonic=t.non_monotonic_count.astype(np.float64),
    )
    out.ranges.update(dropped_frames=t.gaps, non_monotonic_timestamps=t.non_monotonic)


def _smoothness(
    motion: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics, claims: ClaimSet
) -> None:
    """Jerk spikes, velocity jumps and LDLJ of the commanded trajectory ``motion``."""
    scales = ref.trajectory_scales
    spikes = smoothness.jerk_spikes(
        motion,
        scales=scales,
        pooled=ref.smoothness,
        spike_magnitude=claims.parameter("jerk_spike_rate", "spike_magnitude"),
        own_steps=claims.parameter("jerk_spike_rate", "impulse_own_steps"),
    )
    jumps = smoothness.velocity_discontinuities(
        motion,
        scales=scales,
        pooled=ref.smoothness,
        jump_speed=claims.parameter("velocity_discontinuity_rate", "jump_speed"),
    )
    out.values.update(
        ldlj=smoothness.ldlj_windowed(motion, scales=scales),
        jerk_spike_rate=spikes.rate,
        n_jerk_spikes=spikes.count.astype(np.float64),
        velocity_discontinuity_rate=jumps.rate,
    )
    out.ranges.update(jerk_spikes=spikes.spikes, velocity_discontinuity=jumps.ranges)


def _task(
    batch: EpisodeBatch,
    motion: EpisodeBatch,
    ref: AuditReference,
    out: EpisodeMetrics,
    claims: ClaimSet,
    frozen: faults.FrozenBlocks,
) -> None:
    lengths = batch.lengths
    short = lengths < ref.length_fences.of(batch.task_index, batch.n_episodes)
    truncation = task.truncated(
        batch,
        short=short,
        scales=ref.scales,
        reference_final=ref.reference_final,
        distance_threshold=ref.final_distance_threshold,
    )
    # truncated: short AND (ends far from the usual end state OR is cut off mid-motion)
    final_speed = task.final_speed(motion, scales=ref.trajectory_scales)
    is_truncated = truncation.truncated | (short & (final_speed > ref.final_speed_threshold))
    idle = task.idle_segments(  # still: the commanded trajectory stands (a zero delta)
        motion,
        scales=ref.trajectory_scales,
        speed_threshold=claims.parameter("idle_rate", "idle_speed_steps"),
        frozen=frozen.ranges,  # exact repeats after the start are frozen_block, not idle
    )
    idle_steps = np.maximum(idle.idle_start_steps, idle.idle_end_steps)
    out.values.update(
        length=lengths.astype(np.float64),
        duration_s=lengths * ref.scales.nominal_dt_s,
        short_episode=short.astype(np.float64),
        truncated=is_truncated.astype(np.float64),
        final_distance=truncation.final_distance,
        idle_start_s=idle.idle_start_s,
        idle_end_s=idle.idle_end_s,
        idle_rate=np.minimum(idle_steps / lengths, 1.0),
    )
    out.ranges.update(idle=_concat_ranges(idle.idle_start, idle.idle_end))
    if ref.gripper is not None:
        grip = task.gripper_events(batch, scales=ref.scales, pooled=ref.gripper)
        out.values.update(
            contact_density=grip.contact_density, grasp_event_rate=grip.grasp_event_rate
        )


HOLD_STILL_CONTROLS = smoothness.VELOCITY_CONTROLS  # a zero or repeated command holds still


def _no_runs(n_episodes: int) -> tuple[NDArray[np.int64], StepRanges]:
    return np.zeros(n_episodes, np.int64), StepRanges.empty()


def _frozen(batch: EpisodeBatch, ref: AuditReference, claims: ClaimSet) -> faults.FrozenBlocks:
    if batch.source.control in HOLD_STILL_CONTROLS:  # a repeated command = keep moving/holding
        return faults.FrozenBlocks(np.zeros(batch.n_episodes), *_no_runs(batch.n_episodes))
    return faults.frozen_blocks(
        batch,
        scales=ref.scales,
        min_steps=int(claims.parameter("frozen_rate", "min_steps")),
        min_fraction=claims.parameter("frozen_rate", "min_fraction"),
    )


def _motion_counts(
    batch: EpisodeBatch, ref: AuditReference, shape: tuple[int, int]
) -> tuple[NDArray, NDArray]:
    """(n_episodes, d) each: the reference's moving and eligible counts for every episode,
    its own task's (``ref.task_motion``) where its task has them, else the pooled ones."""
    n_moving = np.zeros(shape[1]) if ref.n_moving is None else ref.n_moving
    n_eligible = np.zeros(shape[1]) if ref.n_eligible is None else ref.n_eligible
    n_moving = np.broadcast_to(n_moving, shape)
    n_eligible = np.broadcast_to(n_eligible, shape)
    if ref.task_motion is None:
        return n_moving, n_eligible
    row = task.task_rows(ref.task_motion.tasks, batch.task_index, batch.n_episodes)
    own = row >= 0
    if not own.any():
        return n_moving, n_eligible
    n_moving, n_eligible = n_moving.copy(), n_eligible.copy()
    n_moving[own] = ref.task_motion.n_moving[row[own]]
    n_eligible[own] = ref.task_motion.n_eligible[row[own]]
    return n_moving, n_eligible


def _dead(batch: EpisodeBatch, ref: AuditReference, claims: ClaimSet) -> NDArray[np.bool_]:
    """Dead dims per episode against the reference's other episodes (leave-one-out)."""
    rate_min = claims.parameter("n_dead_dims", "moving_rate_min")
    min_episodes = int(claims.parameter("n_dead_dims", "min_episodes"))
    ranges = _ranges_for(batch, ref)  # one pass: constant and moving from the same ranges
    noise = ref.scales.noise("action", ranges.shape[1])
    eligible = segment_extent(batch.action, batch.offsets)[2] >= 2
    with np.errstate(invalid="ignore"):
        moves = ranges > noise
        constant = eligible & (ranges <= noise)
    n_moving, n_eligible = _motion_counts(batch, ref, moves.shape)
    if ref.measured_on == id(batch.action):  # the episode is part of its own reference
        others_moving = n_moving - moves
        others = n_eligible - (moves | constant)
    else:
        others_moving, others = n_moving, n_eligible
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = others_moving / others
    resolution = ref.scales.resolution("action", moves.shape[1])
    typical = np.full(moves.shape[1], np.inf)
    if ref.typical_episode_range is not None:
        typical = np.nan_to_num(ref.typical_episode_range, nan=0.0)
    coarse = typical < DEAD_MIN_RANGE_QUANTA * resolution  # motion of < 5 quanta: see faults
    return (
        constant
        & (others >= min_episodes - 1)
        & (rate >= rate_min)
        & ~ref.dataset_dead
        & ~coarse[None, :]
    )


def _faults(
    batch: EpisodeBatch,
    ref: AuditReference,
    out: EpisodeMetrics,
    claims: ClaimSet,
    frozen: faults.FrozenBlocks,
) -> EpisodeMetrics:
    bad = faults.non_finite(batch)
    zeroed = faults.zeroed_blocks(
        batch, scales=ref.scales, min_steps=int(claims.parameter("zeroed_rate", "min_steps"))
    )
    dead = _dead(batch, ref, claims)
    if batch.source.control in HOLD_STILL_CONTROLS:  # an all-zero command = hold still
        zeroed = faults.ZeroedBlocks(np.zeros(batch.n_episodes), *_no_runs(batch.n_episodes))
    out.values.update(
        n_non_finite_steps=bad.n_non_finite_steps.astype(np.float64),
        frozen_rate=frozen.frozen_rate,
        zeroed_rate=zeroed.zeroed_rate,
        n_dead_dims=dead.sum(axis=1).astype(np.float64),
    )
    out.ranges.update(non_finite=bad.ranges, frozen_block=frozen.ranges, zeroed_block=zeroed.ranges)
    # placeholders: every driver fills them from its duplicate links (audit.scoring)
    out.values.update(
        is_exact_duplicate=np.zeros(batch.n_episodes),
        near_duplicate_distance=np.full(batch.n_episodes, np.inf),
        novelty=np.full(batch.n_episodes, np.nan),
    )
    duplicate_of = np.full(batch.n_episodes, -1, np.int64)
    return EpisodeMetrics(out.values, out.ranges, duplicate_of, dead)


def _concat_ranges(a: StepRanges, b: StepRanges) -> StepRanges:
    return StepRanges(
        np.concatenate([a.episode_position, b.episode_position]),
        np.concatenate([a.start_step, b.start_step]),
        np.concatenate([a.stop_step, b.stop_step]),
    )


def compute_episode_metrics(
    batch: EpisodeBatch,
    *,
    reference: AuditReference | None = None,
    claims: ClaimSet | None = None,
) -> EpisodeMetrics:
    """Every per-episode metric of ``batch``, scored against ``reference``.

    Parameters
    ----------
    batch : EpisodeBatch
    reference : AuditReference or None, default=None
        Dataset scales and fences; measured on ``batch`` when None.
    claims : ClaimSet or None, default=None
        Source of detector parameters (what counts as a spike); the registry when None.

    Returns
    -------
    EpisodeMetrics
        Metric names are listed in docs/metrics.md. The duplicate-dependent values
        (``is_exact_duplicate``, ``near_duplicate_distance``, ``novelty``) are placeholders
        (0, inf, NaN): duplicates need every episode, so each driver links them
        (:mod:`calibra_engine.audit.duplicates`) and :func:`~calibra_engine.audit.scoring.score_episodes`
        fills them in.
    """
    reference = measure_reference(batch) if reference is None else reference
    claims = load_claims() if claims is None else claims
    out = EpisodeMetrics({}, {}, np.full(batch.n_episodes, -1, np.int64), np.zeros((0, 0), bool))
    _temporal(batch, reference, out, claims)
    motion = smoothness.commanded_motion(batch)  # the batch itself for position targets
    _smoothness(motion, reference, out, claims)
    frozen = _frozen(batch, reference, claims)
    _task(batch, motion, reference, out, claims, frozen)
    return _faults(batch, reference, out, claims, frozen)
