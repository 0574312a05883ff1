"""Temporal stability: clock jitter, dropped steps and non-monotonic timestamps per episode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics._segments import (
    StepRanges,
    segment_count,
    segment_sum,
    step_diff,
)
from calibra_engine.metrics.scales import DatasetScales, nominal_dt_s

__all__ = ["TemporalMetrics", "temporal_metrics"]

# One missing step gives Δt = 2 × nominal *exactly*; float32 timestamps (LeRobot) move Δt by
# up to ~2e-3 relative after 10 minutes at 30 Hz, so the comparison gets a 1% allowance.
GAP_TOLERANCE = 0.99


@dataclass(frozen=True)
class TemporalMetrics:
    """Per-episode clock statistics (arrays of shape (n_episodes,) unless noted).

    Attributes
    ----------
    jitter_cv : ndarray of float64
        std(Δt) / mean(Δt) (population std) over the episode's *regular* intervals
        (0 < Δt ≤ dropout_factor · nominal); gaps and backwards steps are reported separately
        so one dropout does not masquerade as jitter. 0 for synthesized timestamps; NaN for
        one-step episodes or when no regular interval exists.
    dropout_rate : ndarray of float64
        Fraction of finite intervals that are gaps (Δt ≥ 0.99 · dropout_factor · nominal Δt);
        NaN for one-step episodes.
    n_missing_steps : ndarray of int64
        Σ (round(Δt / nominal) − 1) over the gap intervals.
    n_gaps : ndarray of int64
        Number of gap intervals.
    gaps : StepRanges
        One 2-step range per gap: the step before and the step after it.
    gap_duration_s : ndarray of shape (n_gap_ranges,), float64
        Δt of each gap, in seconds, aligned with ``gaps``.
    non_monotonic_count : ndarray of int64
        Intervals with Δt < 0 (the clock went backwards).
    duplicate_count : ndarray of int64
        Intervals with Δt == 0 (a repeated timestamp).
    non_monotonic : StepRanges
        One 2-step range per backwards interval.
    duplicates : StepRanges
        One 2-step range per repeated timestamp.
    nominal_dt_s : float
        The nominal interval the rates were measured against.
    """

    jitter_cv: NDArray[np.float64]
    dropout_rate: NDArray[np.float64]
    n_missing_steps: NDArray[np.int64]
    n_gaps: NDArray[np.int64]
    gaps: StepRanges
    gap_duration_s: NDArray[np.float64]
    non_monotonic_count: NDArray[np.int64]
    duplicate_count: NDArray[np.int64]
    non_monotonic: StepRanges
    duplicates: StepRanges
    nominal_dt_s: float


def _interval_ranges(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> StepRanges:
    """2-step ranges (step before, step after) for every flagged interval row."""
    rows = np.flatnonzero(mask)
    episode = np.searchsorted(offsets, rows, side="right") - 1
    after = rows - offsets[episode]
    return StepRanges(episode.astype(np.int64), after - 1, after + 1)


def _jitter_cv(
    dt_s: NDArray[np.float64], regular: NDArray[np.bool_], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Population CV of the regular intervals per episode (two-pass for accuracy).

    ``segment_mean`` of the regular Δt and of their squared deviations, with the zeros
    and counts formed once from ``regular`` (regular intervals are finite): same sums.
    """
    starts = offsets[:-1]
    n_regular = _count(regular, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        total_s = np.add.reduceat(np.where(regular, dt_s, 0.0), starts)
        mean_s = np.where(n_regular > 0, total_s / np.maximum(n_regular, 1), np.nan)
        deviation = dt_s - np.repeat(mean_s, np.diff(offsets))
        deviation *= deviation
        spread = np.add.reduceat(np.where(regular, deviation, 0.0), starts)
        variance = np.where(n_regular > 0, spread / np.maximum(n_regular, 1), np.nan)
        return np.sqrt(variance) / mean_s


def _count(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """``segment_count``, skipped when nothing is flagged (the usual case for faults)."""
    if not mask.any():
        return np.zeros(offsets.size - 1, np.int64)
    return segment_count(mask, offsets)


def temporal_metrics(
    batch: EpisodeBatch,
    *,
    dropout_factor: float,
    scales: DatasetScales | None = None,
) -> TemporalMetrics:
    """Jitter, dropouts and clock faults of every episode's timestamps.

    Δt is computed in float64 from ``batch.timestamp_s`` as stored, with no rounding.
    Sources that store float32 seconds (LeRobot writes ``frame_index / fps`` as float32)
    carry a quantization error of ~1 ulp (≈4e-6 s at 60 s), i.e. a CV of ~1e-4 at 30 Hz:
    far below the ~0.01 level where jitter starts to matter, so it is not corrected.
    Non-finite timestamps make their two intervals missing (excluded everywhere).

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    scales : DatasetScales or None, default=None
        Source of the nominal interval (``nominal_dt_s``: 1 / fps_hz when declared, else the
        median Δt); measured on ``batch`` when None.
    dropout_factor : float
        An interval of at least ``dropout_factor`` × nominal (1% allowance for float32
        rounding) is a gap (claim ``temporal.n_missing_steps`` parameter
        ``dropout_factor``). One missing step gives exactly 2× nominal, so 2.0 catches
        every single drop, while 30% Gaussian jitter reaches it on only 0.04% of intervals.

    Returns
    -------
    TemporalMetrics
        Per-episode arrays of shape (n_episodes,) plus gap/backwards-step ranges.

    Raises
    ------
    OptionError
        ``dropout_factor`` is not greater than 1.

    References
    ----------
    Jitter as a coefficient of variation of the sampling interval: IEEE Std 1139-2022
    (time-interval error statistics), applied to control-loop step intervals.
    """
    if not dropout_factor > 1.0:
        raise OptionError(f"dropout_factor must be > 1; found {dropout_factor}")
    nominal_s = float(nominal_dt_s(batch) if scales is None else scales.nominal_dt_s)
    offsets = batch.offsets
    dt_s = step_diff(batch.timestamp_s, offsets)
    finite = np.isfinite(dt_s)
    with np.errstate(invalid="ignore"):
        is_gap = finite & (dt_s >= GAP_TOLERANCE * dropout_factor * nominal_s)
        is_backwards = finite & (dt_s < 0)
        is_duplicate = finite & (dt_s == 0)
        regular = finite & (dt_s > 0) & ~is_gap
        missing = np.where(is_gap, np.rint(dt_s / nominal_s) - 1.0, 0.0)
    n_intervals = segment_count(finite, offsets)
    n_gaps = _count(is_gap, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        dropout_rate = np.where(n_intervals > 0, n_gaps / np.maximum(n_intervals, 1), np.nan)
    jitter_cv = _jitter_cv(dt_s, regular, offsets)
    if batch.timestamps_synthesized:
        jitter_cv = np.where(np.diff(offsets) > 1, 0.0, np.nan)
    return TemporalMetrics(
        jitter_cv=jitter_cv,
        dropout_rate=dropout_rate,
        n_missing_steps=(
            np.rint(segment_sum(missing, offsets)).astype(np.int64)
            if is_gap.any()
            else np.zeros(offsets.size - 1, np.int64)
        ),
        n_gaps=n_gaps,
        gaps=_interval_ranges(is_gap, offsets),
        gap_duration_s=dt_s[is_gap],
        non_monotonic_count=_count(is_backwards, offsets),
        duplicate_count=_count(is_duplicate, offsets),
        non_monotonic=_interval_ranges(is_backwards, offsets),
        duplicates=_interval_ranges(is_duplicate, offsets),
        nominal_dt_s=nominal_s,
    )
