"""Velocity discontinuities: steps whose speed jumps far beyond the dataset's fast step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics._blocks import (
    step_diff_rows,
    sum_of_squares,
)
from calibra_engine.metrics._columns import (
    Column,
    batch_shared,
    speed_key,
)
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
    segment_count,
)
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.metrics.smoothness.scales import (
    SmoothnessScales,
    _episode_speeds,
    smoothness_scales,
)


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

    v_t = Δx_t / ``pooled.velocity_step`` per dim (x of positions: a delta/velocity command
    goes through :func:`~calibra_engine.metrics.smoothness.commanded_motion` first, so v is
    the command itself), jump_t = ‖v_t − v_{t−1}‖ / max(``pooled.speed``, the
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
    unit = pooled.step if pooled.velocity_step is None else pooled.velocity_step
    own_speed = batch_shared(batch).get(speed_key(column, unit))
    with np.errstate(invalid="ignore"):
        if own_speed is None:
            own_speed = _episode_speeds(batch, values, unit)
        scale = np.fmax(pooled.speed, np.nan_to_num(own_speed, nan=0.0))
        jump = np.empty(batch.n_steps)
        for block in values.blocks:
            rows = values.values(block)
            velocity = step_diff_rows(rows, block.offsets) / unit[:, None]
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
