"""Per-episode metric table: every kernel run once over all episodes against one reference."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.metrics import faults, smoothness, task, temporal
from calibra_engine.metrics._segments import StepRanges
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = ["AuditReference", "EpisodeMetrics", "compute_episode_metrics", "measure_reference"]

DEAD_DIMENSION_MOVING_RATE = 0.9  # a dim is "dead" in an episode only if it moves in ≥90% of others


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
    length_fence_steps: float
    reference_final: NDArray[np.float64]
    final_distance_threshold: float
    moving_rate: NDArray[np.float64]
    dataset_dead: NDArray[np.bool_]
    n_episodes: int
    final_speed_threshold: float = float("inf")


def measure_reference(batch: EpisodeBatch) -> AuditReference:
    """Measure the :class:`AuditReference` of ``batch`` (all episodes)."""
    scales = dataset_scales(batch)
    gripper_values, _ = task.gripper_channel(batch)
    _, fence = task.episode_length_flags(batch.lengths)
    everything_short = np.ones(batch.n_episodes, dtype=bool)
    truncation = task.truncated(batch, short=everything_short, scales=scales)
    dead = faults.dead_dimensions(batch)
    return AuditReference(
        scales=scales,
        smoothness=smoothness.smoothness_scales(batch, scales=scales),
        gripper=None if gripper_values is None else task.gripper_scale(gripper_values),
        length_fence_steps=fence,
        reference_final=truncation.reference_final,
        final_distance_threshold=truncation.threshold,
        moving_rate=dead.moving_rate,
        dataset_dead=dead.dataset_dead,
        n_episodes=batch.n_episodes,
        final_speed_threshold=task.tukey_upper_fence(task.final_speed(batch, scales=scales)),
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


def _temporal(batch: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics) -> None:
    t = temporal.temporal_metrics(batch, scales=ref.scales)
    out.values.update(
        jitter_cv=t.jitter_cv,
        dropout_rate=t.dropout_rate,
        n_missing_steps=t.n_missing_steps.astype(np.float64),
        n_non_monotonic=t.non_monotonic_count.astype(np.float64),
    )
    out.ranges.update(dropped_frames=t.gaps, non_monotonic_timestamps=t.non_monotonic)


def _smoothness(
    batch: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics, claims: ClaimSet
) -> None:
    spikes = smoothness.jerk_spikes(
        batch,
        scales=ref.scales,
        pooled=ref.smoothness,
        threshold=claims.parameter("jerk_spike_rate", "spike_magnitude", 30.0),
    )
    jumps = smoothness.velocity_discontinuities(
        batch,
        scales=ref.scales,
        pooled=ref.smoothness,
        threshold=claims.parameter("velocity_discontinuity_rate", "jump_speed", 6.0),
    )
    out.values.update(
        ldlj=smoothness.ldlj_windowed(batch, scales=ref.scales),
        jerk_spike_rate=spikes.rate,
        n_jerk_spikes=spikes.count.astype(np.float64),
        velocity_discontinuity_rate=jumps.rate,
    )
    out.ranges.update(jerk_spikes=spikes.spikes, velocity_discontinuity=jumps.ranges)


def _task(batch: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics) -> None:
    lengths = batch.lengths
    short = lengths < ref.length_fence_steps
    truncation = task.truncated(
        batch,
        short=short,
        scales=ref.scales,
        reference_final=ref.reference_final,
        distance_threshold=ref.final_distance_threshold,
    )
    # truncated: short AND (ends far from the usual end state OR is cut off mid-motion)
    ends_moving = task.final_speed(batch, scales=ref.scales) > ref.final_speed_threshold
    is_truncated = truncation.truncated | (short & ends_moving)
    idle = task.idle_segments(batch, scales=ref.scales)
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


def _faults(batch: EpisodeBatch, ref: AuditReference, out: EpisodeMetrics) -> EpisodeMetrics:
    bad = faults.non_finite(batch)
    frozen = faults.frozen_blocks(batch, scales=ref.scales)
    zeroed = faults.zeroed_blocks(batch, scales=ref.scales)
    constant = faults.dead_dimensions(batch).is_constant
    dead = constant & (ref.moving_rate >= DEAD_DIMENSION_MOVING_RATE) & ~ref.dataset_dead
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
    _temporal(batch, reference, out)
    _smoothness(batch, reference, out, claims)
    _task(batch, reference, out)
    return _faults(batch, reference, out)
