"""Angles stored on a circle: a dimension that wraps at ±π, 0/2π, ±180° or 0/360°, read unwrapped.

An orientation angle (an end effector's roll near ±π for a top-down grasp, a yaw) or a
continuous joint stored in [-π, π) jumps by about 2π when it crosses the cut, though it moved
one ordinary step. The jump is an artifact of how the angle is written down, not motion:
read as motion, it is a velocity jump and a jerk spike in every episode that crosses.

**Rule** (per episode and dimension, with no dataset context, so every driver reads each
episode alike): a step of dimension d is a *wrap* of period P (2π for radians, 360 for
degrees) when

1. every value of d in the episode lies on one window of that period, [-P/2, P/2] or [0, P]
   (to within ``WINDOW_TOLERANCE`` of P/2, for rounding: float32 π is above π): the episode
   stores d on the circle;
2. the step's change exceeds P/2: more than half a turn in one step, which no joint or
   orientation makes at a recording's rate;
3. the change less the nearest whole number of turns is at most P/4: across the cut, it is
   an ordinary step.

A dimension that is not an angle passes all three only by crossing three quarters of the
window in one step (a normalized [-1, 1] command, metres or a gripper opening can never jump
more than π; servo ticks leave both windows); such a jump is then read as the short way round.

:func:`unwrapped_angles` adds the whole turns back, so within an episode the angle is
continuous from its first value (each episode stays on the branch it starts on). Dims that an
episode holds as one rotation vector or quaternion switching name
(:mod:`calibra_engine.metrics.rotations`) are left to that rule in that episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics._segments import (
    episode_cumsum,
    memo,
    offsets_key,
    step_diff,
    step_episode,
)
from calibra_engine.metrics.rotations import rotation_flips

__all__ = ["ANGLE_PERIODS", "WINDOW_TOLERANCE", "AngleWraps", "angle_wraps", "unwrapped_angles"]

ANGLE_PERIODS = {"rad": 2.0 * np.pi, "deg": 360.0}  # unit -> one turn
WINDOW_TOLERANCE = 1e-3  # of P/2: float32 rounding of ±π or ±180 stays on the window


@dataclass(frozen=True)
class AngleWraps:
    """The wraps of one (n_steps, d) column.

    Attributes
    ----------
    dims : ndarray of shape (k,), int64
        Dimensions with at least one wrap, ascending.
    units : tuple of str
        ``"rad"`` or ``"deg"`` per entry of ``dims`` (the period of its first wrap).
    n_episodes : ndarray of shape (k,), int64
        Episodes in which each of those dimensions wraps.
    rows : ndarray of shape (m,), int64
        Step (row) of every wrap.
    columns : ndarray of shape (m,), int64
        Its dimension.
    turns : ndarray of shape (m,), float64
        The change it removes: the whole turns (a multiple of the period) in the raw step.
    """

    dims: NDArray[np.int64]
    units: tuple[str, ...]
    n_episodes: NDArray[np.int64]
    rows: NDArray[np.int64]
    columns: NDArray[np.int64]
    turns: NDArray[np.float64]

    @property
    def any(self) -> bool:
        return bool(self.rows.size)


def _on_window(high: NDArray, low: NDArray, period: float) -> NDArray[np.bool_]:
    """(n_episodes, d): the episode's values lie on [-P/2, P/2] or [0, P] and span over P/2."""
    half = 0.5 * period
    slack = WINDOW_TOLERANCE * half
    with np.errstate(invalid="ignore"):
        centred = (low >= -half - slack) & (high <= half + slack)
        positive = (low >= -slack) & (high <= period + slack)
        return (centred | positive) & (high - low > half)  # NaN extents (no value) are False


def angle_wraps(values: NDArray, offsets: NDArray[np.int64]) -> AngleWraps:
    """:class:`AngleWraps` of ``values`` (module docstring's rule); remembered per read-only column.

    In an episode where dims are read as one rotation (a rotation vector or quaternion that
    switches name, :func:`~calibra_engine.metrics.rotations.rotation_flips`), those dims are
    not read as single angles.

    Parameters
    ----------
    values : ndarray of shape (n_steps, d)
    offsets : ndarray of shape (n_episodes + 1,)
    """
    return memo(values, ("angle_wraps", offsets_key(offsets)), lambda: _wraps(values, offsets))


def _wraps(values: NDArray, offsets: NDArray[np.int64]) -> AngleWraps:
    none = np.zeros(0, np.int64)
    empty = AngleWraps(none, (), none, none, none, np.zeros(0))
    if values.ndim != 2 or not values.shape[0]:
        return empty
    high, low, _ = segment_extent(values, offsets)  # memoized: dead dims read it too
    windows = {unit: _on_window(high, low, period) for unit, period in ANGLE_PERIODS.items()}
    candidate = np.flatnonzero(np.any([w.any(axis=0) for w in windows.values()], axis=0))
    if not candidate.size:  # the common case: no episode could wrap; one (n_episodes, d) test
        return empty
    rotation = rotation_flips(values, offsets).taken  # dims read as one rotation, per episode
    for window in windows.values():
        window &= ~rotation
    episode = step_episode(offsets)
    rows, columns, turns = [], [], []
    for dim in candidate:  # loop over candidate dims only; steps vectorized
        change = step_diff(values[:, dim], offsets)
        found = np.zeros(values.shape[0], bool)
        removed = np.zeros(values.shape[0])
        for unit, period in ANGLE_PERIODS.items():
            on = windows[unit][:, dim][episode]
            with np.errstate(invalid="ignore"):
                whole = period * np.round(change / period)
                wrap = on & (np.abs(change) > 0.5 * period)
                wrap &= np.abs(change - whole) <= 0.25 * period
            wrap &= ~found
            found |= wrap
            removed[wrap] = whole[wrap]
        at = np.flatnonzero(found)
        rows.append(at)
        columns.append(np.full(at.size, dim, np.int64))
        turns.append(removed[at])
    rows_all, columns_all, turns_all = (np.concatenate(x) for x in (rows, columns, turns))
    if not rows_all.size:
        return empty
    dims, first = np.unique(columns_all, return_index=True)
    first_turn = np.abs(turns_all[first])
    units = tuple("deg" if t > 1.5 * ANGLE_PERIODS["rad"] else "rad" for t in first_turn)
    n_episodes = np.array(
        [np.unique(episode[rows_all[columns_all == d]]).size for d in dims], dtype=np.int64
    )
    return AngleWraps(dims, units, n_episodes, rows_all, columns_all, turns_all)


def unwrapped_angles(
    values: NDArray[np.float64], offsets: NDArray[np.int64], wraps: AngleWraps
) -> NDArray[np.float64]:
    """``values`` (float64, changed in place and returned) with every wrap's turns added back.

    Continuous within each episode: each keeps its first value, and a later step lies the
    short way round from the one before it.
    """
    correction = np.zeros((values.shape[0], wraps.dims.size))
    correction[wraps.rows, np.searchsorted(wraps.dims, wraps.columns)] = wraps.turns
    values[:, wraps.dims] -= episode_cumsum(correction, offsets)  # the turns so far
    return values
