"""Dataset-level robust scales that make per-episode metrics unit-free and length-unbiased."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._segments import step_diff

__all__ = ["DatasetScales", "dataset_scales", "nominal_dt_s", "quantile_sample"]


@dataclass(frozen=True)
class DatasetScales:
    """Robust per-dimension scales measured once over a whole dataset.

    Per-episode metrics divide by these instead of by the episode's own statistics, so
    an episode's score does not depend on how long it is, and raw servo ticks and radians
    become comparable. Watch mode passes the scales of the dataset so far.

    Attributes
    ----------
    nominal_dt_s : float
        1 / fps_hz when declared, else the median step interval.
    action_step : ndarray of shape (n_action_dims,)
        Median |a_t - a_{t-1}| per dimension over moving steps (|Δa| > 0); 1.0 for a
        dimension that never moves.
    action_range : ndarray of shape (n_action_dims,)
        Interquartile range of each action dimension; falls back to the full range, then 1.0.
    state_step, state_range : ndarray of shape (n_state_dims,) or None
        The same for ``state``.
    """

    nominal_dt_s: float
    action_step: NDArray[np.float64]
    action_range: NDArray[np.float64]
    state_step: NDArray[np.float64] | None = None
    state_range: NDArray[np.float64] | None = None


MAX_QUANTILE_SAMPLES = 250_000


def quantile_sample(values: NDArray) -> NDArray:
    """Every k-th value, so at most ~MAX_QUANTILE_SAMPLES remain.

    Dataset-level robust scales are medians and percentiles over millions of steps; a
    deterministic stride sample of 250k gives the same value to well under 1% at a
    fraction of the cost of partitioning everything.
    """
    stride = max(1, -(-values.shape[0] // MAX_QUANTILE_SAMPLES))
    return values[::stride]


def _finite_median(values: NDArray[np.float64]) -> float:
    values = quantile_sample(values)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else np.nan


def _step_scale(values: NDArray, offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    with np.errstate(all="ignore"):
        steps = np.abs(step_diff(values, offsets))
    steps[steps == 0] = np.nan  # quantized signals stand still often; scale the moving steps
    scale = np.array([_finite_median(steps[:, d]) for d in range(values.shape[1])])
    return np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)


def _range_one(values: NDArray) -> float:
    values = quantile_sample(values)
    values = values[np.isfinite(values)].astype(np.float64)
    if values.size == 0:
        return 1.0
    q25, q75 = np.percentile(values, [25, 75])
    spread = q75 - q25 if q75 > q25 else float(values.max() - values.min())
    return spread if np.isfinite(spread) and spread > 0 else 1.0


def _range_scale(values: NDArray) -> NDArray[np.float64]:
    return np.array([_range_one(values[:, d]) for d in range(values.shape[1])])


def nominal_dt_s(batch: EpisodeBatch) -> float:
    """Nominal step interval: 1 / fps_hz if declared, else the median positive Δt."""
    if batch.fps_hz:
        return 1.0 / float(batch.fps_hz)
    with np.errstate(all="ignore"):
        dt = step_diff(batch.timestamp_s, batch.offsets)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(np.median(dt)) if dt.size else 1.0


def dataset_scales(batch: EpisodeBatch) -> DatasetScales:
    """Measure :class:`DatasetScales` over every episode of ``batch``."""
    has_state = batch.state is not None
    return DatasetScales(
        nominal_dt_s=nominal_dt_s(batch),
        action_step=_step_scale(batch.action, batch.offsets),
        action_range=_range_scale(batch.action),
        state_step=_step_scale(batch.state, batch.offsets) if has_state else None,
        state_range=_range_scale(batch.state) if has_state else None,
    )
