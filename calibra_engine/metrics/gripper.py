"""Gripper contact and grasps: the closedness channel, its pooled scale, and events.

Part of the task-structure axis (:mod:`calibra_engine.metrics.task` re-exports these names).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, gripper_dims
from calibra_engine.errors import SchemaError
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
    finite_or_nan,
    segment_count,
)
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = ["GripperEvents", "GripperScale", "gripper_channel", "gripper_events", "gripper_scale"]

OPEN_LEVEL, CLOSED_LEVEL = 0.4, 0.6  # hysteresis band on the [0, 1] closedness


@dataclass(frozen=True)
class GripperScale:
    """Dataset-level normalization of the gripper channel.

    Attributes
    ----------
    low, high : float
        5th and 95th percentile of the channel (its units).
    closed_is_high : bool
        True when the channel spends less time above the midpoint; that side is "closed".
    """

    low: float
    high: float
    closed_is_high: bool


@dataclass(frozen=True)
class GripperEvents:
    """Gripper contact and grasp events per episode (NaN everywhere without a gripper).

    Attributes
    ----------
    contact_density : ndarray of shape (n_episodes,), float64
        Fraction of finite steps with closedness > 0.5.
    grasp_event_rate : ndarray of shape (n_episodes,), float64
        Open→closed transitions (with hysteresis) per second, seconds = n_steps · nominal Δt.
    n_grasp_events : ndarray of shape (n_episodes,), int64 (-1 without a gripper)
    closed : StepRanges
        Runs of steps in the (hysteresis) closed state.
    has_gripper : bool
    gripper_name : str or None
        ``extras:<key>`` or the action dim name used.
    """

    contact_density: NDArray[np.float64]
    grasp_event_rate: NDArray[np.float64]
    n_grasp_events: NDArray[np.int64]
    closed: StepRanges
    has_gripper: bool
    gripper_name: str | None


def gripper_channel(
    batch: EpisodeBatch, *, gripper: str | int | None = None
) -> tuple[NDArray[np.float64] | None, str | None]:
    """The gripper column ``(n_steps,)`` and its name, or ``(None, None)``.

    ``gripper``: None auto-detects (``extras["gripper"]``, else the first action dim whose
    name contains "gripper", case-insensitive); a str names an ``extras`` key or action dim;
    an int is an action dim index.

    Raises
    ------
    SchemaError
        An explicitly named channel does not exist.
    """
    names = [n.lower() for n in batch.action_names]
    if gripper is None:
        if "gripper" in batch.extras:
            return finite_or_nan(batch.extras["gripper"][:, 0]), "extras:gripper"
        hits = gripper_dims(batch.action_names)
        if not hits:
            return None, None
        gripper = hits[0]
    if isinstance(gripper, str):
        if gripper in batch.extras:
            return finite_or_nan(batch.extras[gripper][:, 0]), f"extras:{gripper}"
        if gripper.lower() not in names:
            raise SchemaError(
                f"expected gripper channel '{gripper}' in extras or action names; found "
                f"extras {sorted(batch.extras)} and action names {list(batch.action_names)}"
            )
        gripper = names.index(gripper.lower())
    if not 0 <= gripper < batch.action.shape[1]:
        raise SchemaError(
            f"expected gripper action dim in 0..{batch.action.shape[1] - 1}; found {gripper}"
        )
    return finite_or_nan(batch.action[:, gripper]), batch.action_names[gripper]


def gripper_scale(values: NDArray[np.float64]) -> GripperScale:
    """Measure :class:`GripperScale` on a gripper column (all steps of the dataset so far)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return GripperScale(0.0, 1.0, True)
    low, high = (float(q) for q in np.percentile(finite, [5, 95]))
    if high <= low:
        low, high = float(finite.min()), float(finite.max())
    high = high if high > low else low + 1.0
    above = np.mean(finite > 0.5 * (low + high))
    return GripperScale(low, high, closed_is_high=bool(above <= 0.5))


def _hysteresis_closed(closedness: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Schmitt trigger per step: closed at ≥ 0.6, open at ≤ 0.4, else the last decisive state.

    The first step of each episode is always decisive (closed if ≥ 0.5), so the forward fill
    never carries state across an episode boundary.
    """
    with np.errstate(invalid="ignore"):
        decisive = (closedness >= CLOSED_LEVEL) | (closedness <= OPEN_LEVEL)
        state = closedness >= CLOSED_LEVEL
        starts = offsets[:-1]
        decisive[starts] = True
        state[starts] = closedness[starts] >= 0.5
    last = np.maximum.accumulate(np.where(decisive, np.arange(closedness.size), 0))
    return state[last]


def gripper_events(
    batch: EpisodeBatch,
    *,
    gripper: str | int | None = None,
    scales: DatasetScales | None = None,
    pooled: GripperScale | None = None,
) -> GripperEvents:
    """Contact density and grasp rate from the gripper channel.

    The channel is mapped to a closedness in [0, 1] with the dataset 5th/95th percentiles,
    oriented so that 1 is the side of the midpoint the gripper spends *less* time at (grippers
    are open most of a demonstration; this also works for either sign convention). A grasp is
    an open→closed transition of a 0.4/0.6 hysteresis trigger (no chatter from sensor noise).

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    gripper : str, int or None, default=None
        Channel choice, see :func:`gripper_channel`.
    scales : DatasetScales or None, default=None
        ``nominal_dt_s`` for the per-second rate; measured on ``batch`` when None.
    pooled : GripperScale or None, default=None
        Channel normalization; measured on ``batch`` when None (pass it in watch mode).

    Returns
    -------
    GripperEvents

    References
    ----------
    Contact density / grasp events as task-structure descriptors: Belkhale et al. (2023),
    "Data Quality in Imitation Learning", NeurIPS (state diversity and action consistency).
    """
    values, name = gripper_channel(batch, gripper=gripper)
    n_episodes = batch.n_episodes
    if values is None:
        nan = np.full(n_episodes, np.nan)
        return GripperEvents(
            nan, nan.copy(), np.full(n_episodes, -1), StepRanges.empty(), False, None
        )
    scales = dataset_scales(batch) if scales is None else scales
    pooled = gripper_scale(values) if pooled is None else pooled
    closedness = np.clip((values - pooled.low) / (pooled.high - pooled.low), 0.0, 1.0)
    closedness = closedness if pooled.closed_is_high else 1.0 - closedness
    offsets = batch.offsets
    finite = np.isfinite(closedness)
    with np.errstate(invalid="ignore", divide="ignore"):
        density = segment_count(closedness > 0.5, offsets) / segment_count(finite, offsets)
    closed = _hysteresis_closed(closedness, offsets)
    onset = np.zeros_like(closed)
    onset[1:] = closed[1:] & ~closed[:-1]
    onset[offsets[:-1]] = False
    n_events = segment_count(onset, offsets)
    duration_s = batch.lengths * scales.nominal_dt_s
    return GripperEvents(
        contact_density=density,
        grasp_event_rate=n_events / duration_s,
        n_grasp_events=n_events,
        closed=boolean_runs(closed, offsets),
        has_gripper=True,
        gripper_name=name,
    )
