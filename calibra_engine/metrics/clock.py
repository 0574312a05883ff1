"""Clock resolution: timestamps written by a coarse clock (every one a multiple of 10 ms, say).

A recorder that stamps frames with a clock of resolution q rounds every timestamp to a
multiple of q. At 30 fps on a 10 ms clock the intervals are 30 or 40 ms (never 33.3), a
``jitter_cv`` of 0.14 although the frames may have been captured perfectly regularly; on a
1/64 s clock (15.6 ms, a common OS timer tick) 31 or 47 ms. The jitter flag is then true of
the timestamps (they do disagree with 1/fps, and LeRobotDataset checks them against 1/fps
with ``tolerance_s`` = 1e-4 s by default) but its usual cause, an unstable recording loop, is
not the only one: the report names the clock.

Rule: over every episode's intervals between 0 and twice the nominal step, the distinct
values (clustered to ``CLUSTER_TOLERANCE`` of the step: float32 timestamps differ in their
last bits) are at least two and at most ``MAX_LEVELS``, every one lies within that tolerance
of a whole multiple of the smallest gap between them, q, and q is at least ``MIN_RESOLUTION``
of the step and below the step itself (levels that are whole steps are dropped frames, not a
clock). Continuous jitter never passes (its intervals spread over many values that no
common q divides); a clean clock has one value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._segments import segment_count, step_diff

__all__ = [
    "CLUSTER_TOLERANCE",
    "MAX_LEVELS",
    "MIN_RESOLUTION",
    "ClockGrid",
    "RepeatedStamps",
    "clock_grid",
    "frozen_clock",
    "repeated_stamps",
]

CLUSTER_TOLERANCE = 1e-3  # of the nominal step: intervals this close are one value
MAX_LEVELS = 16  # more distinct intervals than this is jitter, not a grid
MIN_RESOLUTION = 0.01  # a clock finer than 1% of the step rounds below what jitter_cv shows


@dataclass(frozen=True)
class ClockGrid:
    """The resolution of the timestamps' clock, when it shows.

    Attributes
    ----------
    resolution_s : float
        q: every interval is a whole multiple of it (0 when no grid shows).
    intervals_s : tuple of float
        The distinct intervals, ascending.
    """

    resolution_s: float
    intervals_s: tuple[float, ...]

    @property
    def coarse(self) -> bool:
        return self.resolution_s > 0


def clock_grid(batch: EpisodeBatch, nominal_dt_s: float) -> ClockGrid:
    """:class:`ClockGrid` of ``batch``'s timestamps (module docstring's rule)."""
    none = ClockGrid(0.0, ())
    if batch.timestamps_synthesized or not nominal_dt_s > 0:
        return none
    with np.errstate(invalid="ignore"):
        dt = step_diff(batch.timestamp_s, batch.offsets)
        dt = np.sort(dt[(dt > 0) & (dt < 2 * nominal_dt_s)])
    if dt.size < 2:
        return none
    tolerance = CLUSTER_TOLERANCE * nominal_dt_s
    new_level = np.r_[True, np.diff(dt) > tolerance]
    if not 2 <= np.count_nonzero(new_level) <= MAX_LEVELS:
        return none
    starts = np.flatnonzero(new_level)
    levels = np.add.reduceat(dt, starts) / np.diff(np.r_[starts, dt.size])
    resolution = float(np.diff(levels).min())
    if not MIN_RESOLUTION * nominal_dt_s <= resolution < (1 - MIN_RESOLUTION) * nominal_dt_s:
        return none  # finer than rounding shows, or whole steps (gaps, not a clock)
    off_grid = np.abs(levels - resolution * np.round(levels / resolution))
    if (off_grid > tolerance).any():
        return none
    return ClockGrid(resolution, tuple(float(v) for v in levels))


@dataclass(frozen=True)
class RepeatedStamps:
    """Timestamps that do not advance.

    Attributes
    ----------
    n_frozen_episodes : int
        Episodes of two or more steps whose every timestamp is the same (a clock never
        written, e.g. all 0): their temporal metrics read nothing.
    n_intervals, n_episodes : int
        Intervals with Δt = 0 in the other episodes (two frames stamped at one time), and the
        episodes that hold them.
    """

    n_frozen_episodes: int
    n_intervals: int
    n_episodes: int


def _repeats(batch: EpisodeBatch) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Per episode: intervals with Δt = 0, and whether that is every interval (two or more)."""
    with np.errstate(invalid="ignore"):
        dt = step_diff(batch.timestamp_s, batch.offsets)
    n_still = segment_count(dt == 0, batch.offsets)  # NaN (first steps, non-finite) is none
    n_intervals = batch.lengths - 1
    return n_still, (n_intervals > 0) & (n_still == n_intervals)


def frozen_clock(batch: EpisodeBatch) -> NDArray[np.bool_]:
    """(n_episodes,): every frame of the episode carries one timestamp (two or more steps)."""
    if batch.n_steps < 2:
        return np.zeros(batch.n_episodes, bool)
    return _repeats(batch)[1]


def repeated_stamps(batch: EpisodeBatch) -> RepeatedStamps:
    """:class:`RepeatedStamps` of ``batch`` (none for synthesized timestamps)."""
    if batch.timestamps_synthesized or batch.n_steps == 0:
        return RepeatedStamps(0, 0, 0)
    n_still, frozen = _repeats(batch)
    partial = ~frozen & (n_still > 0)
    return RepeatedStamps(int(frozen.sum()), int(n_still[partial].sum()), int(partial.sum()))
