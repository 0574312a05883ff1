"""Fault detectors: non-finite values, frozen and zeroed blocks, dead dimensions.

Duplicates (exact and near, as groups) live in :mod:`calibra_engine.audit.duplicates`.

Every detector runs on all episodes at once (flat columns plus ``offsets``) and returns a
frozen dataclass of per-episode arrays, with :class:`StepRanges` for the located faults.
Thresholds are relative to :class:`DatasetScales`, so raw servo ticks and radians are treated
alike. Timestamps going backwards are reported by the temporal metrics, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
    rows_all,
    rows_within,
    segment_count,
)
from calibra_engine.metrics.fingerprint import (
    column_range,
    column_values,
)
from calibra_engine.metrics.scales import (
    DEAD_MIN_RANGE_QUANTA,
    DatasetScales,
    dataset_scales,
    nan_median_rows,
)

__all__ = [
    "DeadDimensions",
    "FrozenBlocks",
    "NonFinite",
    "ZeroedBlocks",
    "dead_dimensions",
    "frozen_blocks",
    "non_finite",
    "zeroed_blocks",
]


@dataclass(frozen=True)
class NonFinite:
    """Steps holding NaN or inf in ``action`` or ``state``.

    Attributes
    ----------
    n_non_finite_steps : ndarray of shape (n_episodes,), int64
    non_finite_rate : ndarray of shape (n_episodes,)
        ``n_non_finite_steps`` / episode length, in [0, 1].
    ranges : StepRanges
        Maximal runs of non-finite steps.
    """

    n_non_finite_steps: NDArray[np.int64]
    non_finite_rate: NDArray[np.float64]
    ranges: StepRanges


@dataclass(frozen=True)
class FrozenBlocks:
    """Mid-episode runs of exactly repeated action vectors.

    Attributes
    ----------
    frozen_rate : ndarray of shape (n_episodes,)
        Fraction of the episode's steps inside flagged frozen blocks, in [0, 1].
    n_frozen_steps : ndarray of shape (n_episodes,), int64
    ranges : StepRanges
        The flagged blocks; every step in ``start_step:stop_step`` holds the same vector.
    """

    frozen_rate: NDArray[np.float64]
    n_frozen_steps: NDArray[np.int64]
    ranges: StepRanges


@dataclass(frozen=True)
class ZeroedBlocks:
    """Runs of steps whose whole action vector is zero.

    Attributes
    ----------
    zeroed_rate : ndarray of shape (n_episodes,)
        Fraction of the episode's steps inside flagged zeroed blocks, in [0, 1].
    n_zeroed_steps : ndarray of shape (n_episodes,), int64
    ranges : StepRanges
    """

    zeroed_rate: NDArray[np.float64]
    n_zeroed_steps: NDArray[np.int64]
    ranges: StepRanges


@dataclass(frozen=True)
class DeadDimensions:
    """Dimensions that never change, per episode and dataset-wide.

    Attributes
    ----------
    is_constant : ndarray of shape (n_episodes, d), bool
        The dimension takes one finite value over the whole episode (at least 2 finite
        steps; shorter episodes are never constant).
    is_dead : ndarray of shape (n_episodes, d), bool
        Flagged: constant in this episode, not dead dataset-wide, and moving in at least
        ``moving_rate_min`` of the other episodes.
    n_dead_dims : ndarray of shape (n_episodes,), int64
        Row sums of ``is_dead``.
    dataset_dead : ndarray of shape (d,), bool
        One finite value over the whole dataset: normalizing by its spread divides by zero.
    moving_rate : ndarray of shape (d,)
        Fraction of episodes (with at least 2 finite steps) in which the dimension moves.
    episode_range : ndarray of shape (n_episodes, d) or None
        Max − min of the finite values per episode (NaN where none), so a caller needing
        the ranges of the same column does not measure them again.
    """

    is_constant: NDArray[np.bool_]
    is_dead: NDArray[np.bool_]
    n_dead_dims: NDArray[np.int64]
    dataset_dead: NDArray[np.bool_]
    moving_rate: NDArray[np.float64]
    episode_range: NDArray[np.float64] | None = None


def _rate(n_flagged: NDArray[np.int64], batch: EpisodeBatch) -> NDArray[np.float64]:
    return n_flagged / batch.lengths.astype(np.float64)


def _ranges_count(ranges: StepRanges, n_episodes: int) -> NDArray[np.int64]:
    return np.bincount(
        ranges.episode_position, weights=ranges.n_steps, minlength=n_episodes
    ).astype(np.int64)


def non_finite(batch: EpisodeBatch) -> NonFinite:
    """Count and locate steps whose action or state holds NaN or ±inf.

    Parameters
    ----------
    batch : EpisodeBatch

    Returns
    -------
    NonFinite
        Per-episode counts, rates and the runs of non-finite steps.
    """
    bad = np.zeros(batch.n_steps, dtype=bool)
    for values in (batch.action, batch.state):
        if values is not None and not np.isfinite(values).all():
            bad |= ~rows_all(np.isfinite(values))
    n_bad = segment_count(bad, batch.offsets)
    return NonFinite(n_bad, _rate(n_bad, batch), boolean_runs(bad, batch.offsets))


def _long_runs(
    ranges: StepRanges,
    lengths: NDArray[np.int64],
    *,
    min_steps: int,
    min_fraction: float,
) -> NDArray[np.bool_]:
    """Runs at least ``max(min_steps, ceil(min_fraction * episode length))`` long."""
    needed = np.maximum(min_steps, np.ceil(min_fraction * lengths[ranges.episode_position]))
    return ranges.n_steps >= needed


def _check_run_options(min_steps: int, min_fraction: float) -> None:
    if min_steps < 1:
        raise OptionError(f"min_steps must be at least 1; found {min_steps}")
    if not 0.0 <= min_fraction <= 1.0:
        raise OptionError(f"min_fraction must be in [0, 1]; found {min_fraction}")


def frozen_blocks(
    batch: EpisodeBatch,
    *,
    min_steps: int,
    min_fraction: float,
    column: str = "action",
    scales: DatasetScales | None = None,
    include_edges: bool = False,
) -> FrozenBlocks:
    """Mid-episode blocks where the whole command vector repeats exactly for a long run.

    Step ``t`` repeats step ``t - 1`` when ``|a_t[d] - a_{t-1}[d]|`` is within the float32
    rounding floor of dimension ``d`` (``scales.noise``: a few ULPs, so a value re-rounded
    through float64 still repeats) for every dimension; static dimensions always repeat.
    A maximal block of ``k``
    identical steps is flagged when ``k >= max(min_steps, ceil(min_fraction * L))`` for an
    episode of ``L`` steps and (unless ``include_edges``) it neither starts at the first nor
    ends at the last step: a robot resting at the start or end is *idle*, reported by the
    task-structure metrics.

    The two-part threshold limits length bias: the step floor keeps short episodes from
    being flagged for a brief pause, the fraction keeps long episodes from being flagged
    for pauses that are short relative to the episode. On the shared real datasets (LeRobot
    SO-101, Piper, Unitree G1), clean mid-episode pauses of quantized servo commands last at
    most 11 steps, at most 5% of an episode; a 20–40% block is flagged at 50, 100 and 200
    steps.

    Parameters
    ----------
    batch : EpisodeBatch
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Measured on ``batch`` when None.
    min_steps : int
        Minimum block length in steps (claim ``faults.frozen_rate`` parameter ``min_steps``).
    min_fraction : float
        Minimum block length as a fraction of the episode length (parameter
        ``min_fraction``).
    include_edges : bool, default=False
        Also flag blocks touching the first or last step.

    Returns
    -------
    FrozenBlocks

    Raises
    ------
    OptionError
        ``min_steps`` < 1 or ``min_fraction`` outside [0, 1].
    """
    _check_run_options(min_steps, min_fraction)
    values = column_values(batch, column)
    scales = dataset_scales(batch) if scales is None else scales
    n_dims = values.shape[1]
    limit = np.where(scales.static(column, n_dims), np.inf, scales.noise(column, n_dims))
    repeats = rows_within(values, limit, steps=True)  # NaN never counts as a repeat
    repeats[batch.offsets[:-1]] = False
    runs = boolean_runs(repeats, batch.offsets)
    blocks = StepRanges(runs.episode_position, runs.start_step - 1, runs.stop_step)
    keep = _long_runs(blocks, batch.lengths, min_steps=min_steps, min_fraction=min_fraction)
    if not include_edges:
        episode_length = batch.lengths[blocks.episode_position]
        keep &= (blocks.start_step > 0) & (blocks.stop_step < episode_length)
    blocks = blocks.where(keep)
    n_frozen = _ranges_count(blocks, batch.n_episodes)
    return FrozenBlocks(_rate(n_frozen, batch), n_frozen, blocks)


def zeroed_blocks(
    batch: EpisodeBatch,
    *,
    min_steps: int,
    column: str = "action",
    scales: DatasetScales | None = None,
    min_fraction: float = 0.0,
    tolerance: float = 1e-6,
) -> ZeroedBlocks:
    """Runs of steps where every dimension is zero, anywhere in the episode.

    A step is zeroed when ``|a_t[d]| <= tolerance * scales.action_range[d]`` for every
    dimension. Requiring *all* dimensions keeps datasets where 0 is an ordinary value of
    some dimensions (grippers, delta actions) clean; a run of ``k`` zeroed steps is flagged
    when ``k >= max(min_steps, ceil(min_fraction * L))``. Unlike frozen blocks, zeroed runs
    at the start or end are flagged too: an all-zero command is not a resting pose.

    Parameters
    ----------
    batch : EpisodeBatch
    column : str, default="action"
    scales : DatasetScales or None, default=None
    min_steps : int
        Claim ``faults.zeroed_rate`` parameter ``min_steps``.
    min_fraction : float, default=0.0
    tolerance : float, default=1e-6
        Largest magnitude counted as zero, in units of the dataset's interquartile range.

    Returns
    -------
    ZeroedBlocks

    Raises
    ------
    OptionError
        ``min_steps`` < 1 or ``min_fraction`` outside [0, 1].
    """
    _check_run_options(min_steps, min_fraction)
    values = column_values(batch, column)
    scales = dataset_scales(batch) if scales is None else scales
    limit = tolerance * column_range(scales, column, values.shape[1])
    zeroed = rows_within(values, limit)
    runs = boolean_runs(zeroed, batch.offsets)
    runs = runs.where(
        _long_runs(runs, batch.lengths, min_steps=min_steps, min_fraction=min_fraction)
    )
    n_zeroed = _ranges_count(runs, batch.n_episodes)
    return ZeroedBlocks(_rate(n_zeroed, batch), n_zeroed, runs)


def dead_dimensions(
    batch: EpisodeBatch,
    *,
    moving_rate_min: float,
    min_episodes: int,
    column: str = "action",
    scales: DatasetScales | None = None,
) -> DeadDimensions:
    """Dimensions with zero variance within an episode or over the whole dataset.

    A dimension that is static in most episodes (a gripper never used in 70% of the
    demonstrations) is normal; a dimension that moves in nearly every other episode but is
    constant in this one points at a disconnected sensor or a dropped channel. An episode's
    dimension is flagged when it is constant there, not dead dataset-wide, and moves in at
    least ``moving_rate_min`` of the *other* episodes (leave-one-out: the episode never
    votes on itself), of which there must be at least ``min_episodes - 1``. Constant means
    max − min within the float32 rounding floor (``scales.noise``), so one-ULP flicker of a
    disconnected channel still reads as constant. A dimension whose typical per-episode
    motion (median range over the episodes where it moves) spans fewer than
    ``DEAD_MIN_RANGE_QUANTA`` (5) quanta is never called dead: at that resolution an episode
    that moves it less than one quantum is expected (a 2° motion recorded in 1° steps), while
    for a dim that typically spans 5 quanta a still episode is a 5x outlier.

    Parameters
    ----------
    batch : EpisodeBatch
    moving_rate_min : float
        Claim ``faults.n_dead_dims`` parameter ``moving_rate_min``.
    min_episodes : int
        Smallest dataset (this episode included) in which the flag can fire (parameter
        ``min_episodes``); with 3, both other episodes must move.
    column : str, default="action"
    scales : DatasetScales or None, default=None
        Noise floor; measured on ``batch`` when None.

    Returns
    -------
    DeadDimensions
        Non-finite values are ignored; episodes with fewer than 2 finite values in a
        dimension count neither as constant nor as moving there.
    """
    if not 0.0 <= moving_rate_min <= 1.0 or min_episodes < 2:
        raise OptionError(
            f"moving_rate_min must be in [0, 1] and min_episodes >= 2; found "
            f"{moving_rate_min}, {min_episodes}"
        )
    values = column_values(batch, column)
    scales = dataset_scales(batch) if scales is None else scales
    noise = scales.noise(column, values.shape[1])
    high, low, n_finite = segment_extent(values, batch.offsets)
    eligible = n_finite >= 2
    with np.errstate(invalid="ignore"):
        is_constant = eligible & (high - low <= noise)
        moving = eligible & (high - low > noise)
    overall_high = np.where(np.isnan(high), -np.inf, high).max(axis=0)
    overall_low = np.where(np.isnan(low), np.inf, low).min(axis=0)
    dataset_dead = np.isfinite(overall_high) & (overall_high - overall_low <= noise)
    n_moving = moving.sum(axis=0)
    n_eligible = eligible.sum(axis=0)
    n_others = n_eligible[None, :] - eligible
    with np.errstate(invalid="ignore", divide="ignore"):
        moving_rate = np.where(n_eligible > 0, n_moving / np.maximum(n_eligible, 1), np.nan)
        others_rate = (n_moving[None, :] - moving) / n_others
    typical = nan_median_rows(np.where(moving, high - low, np.nan))
    resolution = scales.resolution(column, values.shape[1])
    is_dead = (
        is_constant
        & ~dataset_dead[None, :]
        & (n_others >= min_episodes - 1)
        & (others_rate >= moving_rate_min)
        & (typical >= DEAD_MIN_RANGE_QUANTA * resolution)[None, :]
    )
    return DeadDimensions(
        is_constant,
        is_dead,
        is_dead.sum(axis=1).astype(np.int64),
        dataset_dead,
        moving_rate,
        episode_range=high - low,
    )
