"""Log dimensionless jerk (LDLJ) per episode and over fixed-duration windows."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import OptionError
from calibra_engine.metrics._blocks import (
    step_diff_rows,
    sum_of_squares,
)
from calibra_engine.metrics._columns import Column
from calibra_engine.metrics._segments import (
    segment_count,
    segment_max,
    segment_median,
    segment_sum,
    step_diff,
)
from calibra_engine.metrics.clock import frozen_clock
from calibra_engine.metrics.scales import (
    DatasetScales,
    dataset_scales,
)
from calibra_engine.metrics.smoothness.scales import _column_scales


def _derivative(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Backward difference quotient at interval midpoints of (d, n) rows: (d/dt, midpoint_s, Δt_s)."""
    dt_s = step_diff(time_s, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        dt_s = np.where(dt_s > 0, dt_s, np.nan)  # repeated/backwards stamps: missing
        rate = step_diff_rows(values, offsets)
        rate /= dt_s[None, :]
    return rate, time_s - 0.5 * dt_s, dt_s


def ldlj_segments(
    values: NDArray[np.float64], timestamp_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    """LDLJ of each segment ``offsets[i]:offsets[i+1]`` of float64 arrays (kernel of :func:`ldlj`).

    Parameters
    ----------
    values : ndarray of shape (n_steps, d), float64
        Already scale-normalized trajectory; non-finite entries are missing.
    timestamp_s : ndarray of shape (n_steps,), float64
    offsets : ndarray of shape (n_segments + 1,), int64

    Returns
    -------
    ndarray of shape (n_segments,)

    Notes
    -----
    ``EpisodeBatch`` stores actions as float32, whose rounding (~1e-7 relative) swamps the
    third difference of a smooth motion sampled at ≳ 500 Hz; call this on float64 data for
    such rates. At robot control rates (10–100 Hz) float32 is harmless.
    """
    rows = np.array(np.asarray(values).T, dtype=np.float64, order="C")
    return _ldlj_rows(rows, np.asarray(timestamp_s, np.float64), offsets)


def _ldlj_rows(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> NDArray[np.float64]:
    """:func:`ldlj_segments` of a (d, n_steps) float64 column."""
    velocity, velocity_s, dt_s = _derivative(values, time_s, offsets)
    acceleration, acceleration_s, _ = _derivative(velocity, velocity_s, offsets)
    jerk, _, jerk_dt_s = _derivative(acceleration, acceleration_s, offsets)
    speed = np.sqrt(sum_of_squares(velocity))
    jerk_sq = sum_of_squares(jerk) * jerk_dt_s  # rectangle rule, NaN rows skipped
    peak_speed = segment_max(speed, offsets)
    integral = segment_sum(jerk_sq, offsets)
    n_jerk = segment_count(np.isfinite(jerk_sq), offsets)
    n_dt = segment_count(np.isfinite(dt_s), offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        duration_s = np.diff(offsets) * segment_sum(dt_s, offsets) / n_dt  # n · mean Δt
        dlj = duration_s**3 / peak_speed**2 * integral
        out = -np.log(dlj)
    ok = (n_jerk > 0) & np.isfinite(out) & (integral > 0)
    return np.where(ok, out, np.nan)


def ldlj(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float | None = None,
) -> NDArray[np.float64]:
    """Log dimensionless jerk per episode; closer to zero is smoother.

    LDLJ = −ln( (T³ / v_peak²) ∫ ‖d³x/dt³‖² dt ) with x the column divided per dim by
    ``scales`` range (so dims in ticks and radians weigh alike) and v_peak = max ‖dx/dt‖.
    Convention (reproduces the published values): each derivative is the backward difference
    quotient over the actual Δt, placed at the interval midpoint (so velocity, acceleration,
    jerk have n−1, n−2, n−3 samples); the integral is the rectangle rule Σ ‖j_k‖² Δt_k; and
    T = n · mean(Δt) (n samples, i.e. n·dt at a uniform rate, as in the authors' code).
    Golden: Gaussian speed exp(−5t²), t ∈ [−1, 1) at 100 Hz → −5.8163 (paper code: −5.8164);
    minimum-jerk reach at 1 kHz over ≥ 1 s → −ln(204.8) = −5.322 within 0.007.
    Steps with non-finite values or Δt ≤ 0 are missing: derivatives touching them are NaN
    and skipped.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d): ``action``, ``state`` or an ``extras`` key.
    scales : DatasetScales or None, default=None
        Per-dim range scales; measured on ``batch`` when None.
    window_s : float or None, default=None
        None: one value over the whole episode (length-biased: it falls with the number of
        sub-movements). A duration: :func:`ldlj_windowed` with that window.

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN where an episode has fewer than 4 usable steps, never moves, or has zero jerk.

    References
    ----------
    Balasubramanian, Melendez-Calderon, Roby-Brami, Burdet (2015), "On the analysis of
    movement smoothness", J. NeuroEng. Rehabil. 12:112 (peak-speed normalised DLJ; sign
    chosen so that higher is smoother, −ln of the positive jerk cost).
    """
    if window_s is not None:
        return ldlj_windowed(batch, column=column, scales=scales, window_s=window_s)
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    values = Column(batch, column)
    out = np.empty(batch.n_episodes)
    for block in values.blocks:  # segments are independent: each block gives the same values
        block_values = values.values(block)
        block_values /= range_scale[:, None]
        out[block.episodes] = _ldlj_rows(
            block_values,
            batch.timestamp_s[block.rows],
            block.offsets,
        )
    return out


def ldlj_windowed(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float = 2.0,
) -> NDArray[np.float64]:
    """Median LDLJ over fixed non-overlapping windows of each episode (primary LDLJ value).

    An episode whose timestamps never change (every frame stamped at one time: a clock never
    written, :func:`~calibra_engine.metrics.clock.frozen_clock`) is read on the nominal
    clock, as data without timestamps is; elsewhere repeated or backward stamps leave their
    intervals out.

    Windows hold ``w = round(window_s / nominal_dt_s)`` steps (at least 4); an episode with n
    steps gets ``max(n // w, 1)`` windows and the remainder joins its last window, so every
    window spans [w, 2w) steps except in episodes shorter than w. Each window is scored
    independently with the :func:`ldlj` convention; NaN windows are skipped by the median.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Range scales and ``nominal_dt_s``; measured on ``batch`` when None.
    window_s : float, default=2.0
        Window length in seconds (about one reach-and-grasp sub-movement).

    Returns
    -------
    ndarray of shape (n_episodes,)

    Raises
    ------
    OptionError
        ``window_s`` is not positive.

    References
    ----------
    Balasubramanian et al. (2015), J. NeuroEng. Rehabil. 12:112 (LDLJ; its dependence on
    the number of sub-movements motivates scoring fixed windows).
    """
    if not window_s > 0:
        raise OptionError(f"window_s must be > 0 seconds; found {window_s}")
    scales = dataset_scales(batch) if scales is None else scales
    _, range_scale = _column_scales(batch, column, scales)
    window_steps = max(round(window_s / scales.nominal_dt_s), 4)
    lengths = batch.lengths
    n_windows = np.maximum(lengths // window_steps, 1)
    window_offsets = offsets_from_lengths(n_windows)  # episode e: windows w_e .. w_{e+1} - 1
    window_lengths = np.full(int(window_offsets[-1]), window_steps, dtype=np.int64)
    window_lengths[window_offsets[1:] - 1] = lengths - (n_windows - 1) * window_steps
    values = Column(batch, column)
    time_s = _clock_or_nominal(batch, scales.nominal_dt_s)
    per_window = np.empty(window_lengths.size)
    for block in values.blocks:  # windows are independent: each block gives the same values
        windows = slice(
            int(window_offsets[block.episodes.start]), int(window_offsets[block.episodes.stop])
        )
        block_values = values.values(block)
        block_values /= range_scale[:, None]
        per_window[windows] = _ldlj_rows(
            block_values,
            time_s[block.rows],
            offsets_from_lengths(window_lengths[windows]),
        )
    return segment_median(per_window, window_offsets)


def _clock_or_nominal(batch: EpisodeBatch, nominal_dt_s: float) -> NDArray[np.float64]:
    """``batch.timestamp_s``, with every episode whose stamps never change on a nominal clock."""
    frozen = frozen_clock(batch)
    if not frozen.any():
        return batch.timestamp_s
    rows = np.repeat(frozen, batch.lengths)
    time_s = np.array(batch.timestamp_s, dtype=np.float64)
    time_s[rows] = batch.step_in_episode[rows] * nominal_dt_s
    return time_s
