"""Per-episode metric table: every kernel run once over all episodes against one reference."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.reference import AuditReference, measure_reference, ranges_for
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.metrics import faults, smoothness, task, tasks, temporal
from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.metrics.scales import (
    DEAD_MIN_RANGE_QUANTA,
)

__all__ = ["EpisodeMetrics", "compute_episode_metrics"]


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
    reference_final, distance_threshold, speed_threshold = _finals(batch, ref)
    truncation = task.truncated(
        batch,
        short=short,
        scales=ref.scales,
        reference_final=reference_final,
        distance_threshold=distance_threshold,
    )
    # truncated: short AND (ends far from the usual end state OR is cut off mid-motion)
    final_speed = task.final_speed(motion, scales=ref.trajectory_scales)
    is_truncated = truncation.truncated | (short & (final_speed > speed_threshold))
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
    if ref.task_motion is None:
        return n_moving[None, :], n_eligible[None, :]
    found = ref.task_motion
    return (
        tasks.per_episode(n_moving, found.n_moving, found.tasks, batch.task_index, shape[0]),
        tasks.per_episode(n_eligible, found.n_eligible, found.tasks, batch.task_index, shape[0]),
    )


def _finals(batch: EpisodeBatch, ref: AuditReference) -> tuple:
    """Each episode's final-state reference, distance fence and final-speed fence: its
    task's (``ref.task_finals``) where its task has them, else the pooled ones."""
    found = ref.task_finals
    pooled = (ref.reference_final, ref.final_distance_threshold, ref.final_speed_threshold)
    if found is None:
        return pooled
    tables = (found.reference_final, found.distance_threshold, found.speed_threshold)
    return tuple(
        tasks.per_episode(one, table, found.tasks, batch.task_index, batch.n_episodes)
        for one, table in zip(pooled, tables, strict=True)
    )


def _dead(batch: EpisodeBatch, ref: AuditReference, claims: ClaimSet) -> NDArray[np.bool_]:
    """Dead dims per episode against the reference's other episodes (leave-one-out)."""
    rate_min = claims.parameter("n_dead_dims", "moving_rate_min")
    min_episodes = int(claims.parameter("n_dead_dims", "min_episodes"))
    ranges = ranges_for(batch, ref)  # one pass: constant and moving from the same ranges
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
