"""Segment kernels: per-episode reductions and boundary-aware differences over flat columns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "StepRanges",
    "boolean_runs",
    "segment_count",
    "segment_max",
    "segment_mean",
    "segment_median",
    "segment_sum",
    "step_diff",
    "step_episode",
]


def step_episode(offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Episode position of each step, shape (n_steps,)."""
    return np.repeat(np.arange(offsets.size - 1, dtype=np.int64), np.diff(offsets))


def step_diff(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Difference to the previous step; NaN on the first step of every episode.

    Parameters
    ----------
    values : ndarray of shape (n_steps,) or (n_steps, d)
    offsets : ndarray of shape (n_episodes + 1,)
    """
    out = np.empty(values.shape, dtype=np.float64)
    np.subtract(values[1:], values[:-1], out=out[1:], dtype=np.float64)  # one pass, no temp
    out[offsets[:-1]] = np.nan  # never difference across an episode boundary
    return out


def segment_sum(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode sum ignoring NaN; shape (n_episodes,) or (n_episodes, d)."""
    clean = np.where(np.isnan(values), 0.0, values).astype(np.float64, copy=False)
    return np.add.reduceat(clean, offsets[:-1], axis=0)


def segment_count(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Per-episode count of True steps."""
    return np.add.reduceat(mask.astype(np.int64), offsets[:-1], axis=0)


def segment_mean(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode mean over non-NaN steps; NaN where an episode has none."""
    valid = ~np.isnan(values)
    n_valid = segment_count(valid, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n_valid > 0, segment_sum(values, offsets) / np.maximum(n_valid, 1), np.nan)


def segment_max(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode max over non-NaN steps; NaN where an episode has none."""
    out = np.fmax.reduceat(values, offsets[:-1], axis=0).astype(np.float64, copy=False)
    out[np.isneginf(out)] = np.nan  # as before: -inf steps count as missing
    return out


def segment_median(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per-episode median of a 1-D per-step column, ignoring NaN (one global sort)."""
    episode = step_episode(offsets)
    valid = ~np.isnan(values)
    episode, values = episode[valid], values[valid]
    n_episodes = offsets.size - 1
    out = np.full(n_episodes, np.nan)
    if values.size == 0:
        return out
    order = np.lexsort((values, episode))
    sorted_values = values[order]
    counts = np.bincount(episode, minlength=n_episodes)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts > 0
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    out[has] = 0.5 * (sorted_values[lo[has]] + sorted_values[hi[has]])
    return out


@dataclass(frozen=True)
class StepRanges:
    """Columnar list of step ranges (e.g. a frozen block), each inside one episode.

    Attributes
    ----------
    episode_position : ndarray of shape (k,), int64
    start_step : ndarray of shape (k,), int64
        First step of the range, counted within the episode.
    stop_step : ndarray of shape (k,), int64
        One past the last step (exclusive).
    """

    episode_position: NDArray[np.int64]
    start_step: NDArray[np.int64]
    stop_step: NDArray[np.int64]

    @property
    def n_steps(self) -> NDArray[np.int64]:
        """Length of each range in steps."""
        return self.stop_step - self.start_step

    def where(self, keep: NDArray[np.bool_]) -> StepRanges:
        """The ranges where ``keep`` is True."""
        return StepRanges(self.episode_position[keep], self.start_step[keep], self.stop_step[keep])

    @staticmethod
    def empty() -> StepRanges:
        """No ranges."""
        none = np.zeros(0, dtype=np.int64)
        return StepRanges(none, none.copy(), none.copy())


def boolean_runs(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> StepRanges:
    """Maximal runs of True steps, split at episode boundaries.

    Parameters
    ----------
    mask : ndarray of shape (n_steps,), bool
    offsets : ndarray of shape (n_episodes + 1,)
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.size == 0:
        return StepRanges.empty()
    starts_mask = mask.copy()
    starts_mask[1:] &= ~mask[:-1]
    starts_mask[offsets[:-1]] = mask[offsets[:-1]]  # a run never continues across a boundary
    ends_mask = mask.copy()
    ends_mask[:-1] &= ~mask[1:]
    last_rows = offsets[1:] - 1
    ends_mask[last_rows] = mask[last_rows]
    start_rows = np.flatnonzero(starts_mask)
    stop_rows = np.flatnonzero(ends_mask) + 1
    episode = np.searchsorted(offsets, start_rows, side="right") - 1
    base = offsets[episode]
    return StepRanges(episode.astype(np.int64), start_rows - base, stop_rows - base)
