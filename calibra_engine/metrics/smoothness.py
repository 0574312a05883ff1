"""Control smoothness: log dimensionless jerk, jerk spikes and velocity discontinuities."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
    segment_count,
    segment_max,
    segment_median,
    segment_sum,
    step_diff,
)
from calibra_engine.metrics.scales import DatasetScales, dataset_scales, quantile_sample

__all__ = [
    "JerkSpikes",
    "SmoothnessScales",
    "VelocityDiscontinuities",
    "jerk_spikes",
    "ldlj",
    "ldlj_segments",
    "ldlj_windowed",
    "smoothness_scales",
    "velocity_discontinuities",
]

JERK_QUANTILE = 0.90  # pooled jerk scale: bulk of |Δ³a|, robust to <~2% spike-affected steps
SPEED_QUANTILE = 0.95
JERK_FLOOR = 1e-3  # smallest jerk scale, as a fraction of the per-dim step scale  # pooled speed scale: a "fast" step of the dataset


@dataclass(frozen=True)
class SmoothnessScales:
    """Pooled dataset-level scales for step-unit jerk and velocity (one column).

    Attributes
    ----------
    step : ndarray of shape (d,)
        Per-dim step scale (``DatasetScales.action_step`` / ``state_step``), column units.
    jerk : ndarray of shape (d,)
        Per-dim 90th percentile of |Δ³x| (third difference in step units, column units)
        over all finite steps; ``step`` where that is 0 (quantized or mostly still dims).
    speed : float
        95th percentile of ‖Δx / step‖ over all finite steps (dimensionless); 1.0 if 0.
    """

    step: NDArray[np.float64]
    jerk: NDArray[np.float64]
    speed: float


def _values(batch: EpisodeBatch, column: str) -> NDArray[np.float64]:
    if column == "action":
        values = batch.action
    elif column == "state" and batch.state is not None:
        values = batch.state
    elif column in batch.extras:
        values = batch.extras[column]
    else:
        found = ["action", *(["state"] if batch.state is not None else []), *batch.extras]
        raise SchemaError(f"expected a per-step column '{column}'; found {found}")
    values = values.astype(np.float64)
    values[~np.isfinite(values)] = np.nan  # inf - inf would make NaN anyway; keep it uniform
    return values


def _column_scales(
    batch: EpisodeBatch, column: str, scales: DatasetScales
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(step, range) scales of ``column``; ones for a column DatasetScales does not cover."""
    if column == "action":
        return scales.action_step, scales.action_range
    if column == "state" and scales.state_step is not None and scales.state_range is not None:
        return scales.state_step, scales.state_range
    n_dims = _values(batch, column).shape[1]
    return np.ones(n_dims), np.ones(n_dims)


def _finite_quantile(values: NDArray[np.float64], quantile: float) -> float:
    values = quantile_sample(values)
    finite = values[np.isfinite(values)]
    return float(np.quantile(finite, quantile)) if finite.size else np.nan


def _third_difference(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray:
    return step_diff(step_diff(step_diff(values, offsets), offsets), offsets)


def smoothness_scales(
    batch: EpisodeBatch, *, column: str = "action", scales: DatasetScales | None = None
) -> SmoothnessScales:
    """Measure :class:`SmoothnessScales` over every step of ``batch``.

    Watch mode should measure these once on the dataset so far and pass them to
    :func:`jerk_spikes` / :func:`velocity_discontinuities`, like ``DatasetScales``.
    """
    scales = dataset_scales(batch) if scales is None else scales
    step, _ = _column_scales(batch, column, scales)
    values = _values(batch, column)
    third = np.abs(_third_difference(values, batch.offsets))
    jerk = np.array([_finite_quantile(third[:, d], JERK_QUANTILE) for d in range(third.shape[1])])
    # a mostly constant channel (a binary gripper) has a 90th percentile of float32 rounding
    # noise: below a thousandth of its step scale, fall back to the step scale
    jerk = np.where(np.isfinite(jerk) & (jerk > JERK_FLOOR * step), jerk, step)
    speed = np.sqrt(np.sum((step_diff(values, batch.offsets) / step) ** 2, axis=1))
    speed_scale = _finite_quantile(speed, SPEED_QUANTILE)
    speed_scale = speed_scale if np.isfinite(speed_scale) and speed_scale > 0 else 1.0
    return SmoothnessScales(step=np.asarray(step, np.float64), jerk=jerk, speed=speed_scale)


# -- LDLJ ------------------------------------------------------------------------------------
def _derivative(
    values: NDArray[np.float64], time_s: NDArray[np.float64], offsets: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Backward difference quotient placed at interval midpoints: (d/dt, midpoint_s, Δt_s)."""
    dt_s = step_diff(time_s, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        dt_s = np.where(dt_s > 0, dt_s, np.nan)  # repeated/backwards stamps: missing
        rate = step_diff(values, offsets) / dt_s[:, None]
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
    time_s = timestamp_s
    velocity, velocity_s, dt_s = _derivative(values, time_s, offsets)
    acceleration, acceleration_s, _ = _derivative(velocity, velocity_s, offsets)
    jerk, _, jerk_dt_s = _derivative(acceleration, acceleration_s, offsets)
    speed = np.sqrt(np.sum(velocity**2, axis=1))
    jerk_sq = np.sum(jerk**2, axis=1) * jerk_dt_s  # rectangle rule, NaN rows skipped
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
    values = _values(batch, column) / range_scale
    return ldlj_segments(values, batch.timestamp_s, batch.offsets)


def ldlj_windowed(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    window_s: float = 2.0,
) -> NDArray[np.float64]:
    """Median LDLJ over fixed non-overlapping windows of each episode (primary LDLJ value).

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
    last_window = np.repeat(n_windows - 1, lengths)
    window = np.minimum(batch.step_in_episode // window_steps, last_window)
    first_window_row = np.repeat(np.cumsum(n_windows) - n_windows, lengths)
    window_lengths = np.bincount(first_window_row + window, minlength=int(n_windows.sum()))
    values = _values(batch, column) / range_scale
    per_window = ldlj_segments(values, batch.timestamp_s, offsets_from_lengths(window_lengths))
    return segment_median(per_window, offsets_from_lengths(n_windows))


# -- jerk spikes ------------------------------------------------------------------------------
@dataclass(frozen=True)
class JerkSpikes:
    """Jerk-spike events per episode.

    Attributes
    ----------
    rate : ndarray of shape (n_episodes,), float64
        Events per step (``count / n_steps``).
    count : ndarray of shape (n_episodes,), int64
        Spike events (adjacent over-threshold steps merged into one).
    spikes : StepRanges
        One 1-step range per event at its centre step.
    spike_rows : ndarray of shape (n_events,), int64
        Global row of each event's centre step.
    jerk_magnitude : ndarray of shape (n_steps,), float64
        max over dims of |Δ³x_d| / jerk scale_d; NaN on the first 3 steps of an episode.
    threshold : float
        The magnitude above which a step is a spike.
    """

    rate: NDArray[np.float64]
    count: NDArray[np.int64]
    spikes: StepRanges
    spike_rows: NDArray[np.int64]
    jerk_magnitude: NDArray[np.float64]
    threshold: float


def _merge_events(runs: StepRanges, *, max_gap_steps: int) -> StepRanges:
    """Merge runs of one episode separated by at most ``max_gap_steps`` steps."""
    if runs.start_step.size == 0:
        return runs
    new = np.ones(runs.start_step.size, dtype=bool)
    new[1:] = (runs.episode_position[1:] != runs.episode_position[:-1]) | (
        runs.start_step[1:] - runs.stop_step[:-1] > max_gap_steps
    )
    first = np.flatnonzero(new)
    stop = np.maximum.reduceat(runs.stop_step, first)
    return StepRanges(runs.episode_position[first], runs.start_step[first], stop)


def jerk_spikes(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
    threshold: float = 10.0,
) -> JerkSpikes:
    """Isolated jerk outliers, counted as events, against a pooled dataset jerk scale.

    Jerk per dim is the third difference Δ³x in *step units* (not divided by Δt³), so clock
    jitter cannot create spikes, divided by the pooled per-dim scale ``pooled.jerk`` (90th
    percentile of |Δ³x| over the dataset). Because the threshold is a fixed multiple of a
    dataset-level scale, a clean episode's flag probability per step does not depend on its
    length (unlike the seed's μ + 5σ of the episode's own jerk). An impulse of height h at
    step i gives Δ³ = h, −3h, 3h, −h at steps i..i+3; runs of over-threshold steps at most 2
    apart merge into one event whose centre ``(start + stop − 3) // 2`` is i (and the jump
    step for a level shift). Detection needs 3h > threshold · ``pooled.jerk``.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Used to measure ``pooled`` when that is None.
    pooled : SmoothnessScales or None, default=None
        Pooled jerk scale; measured on ``batch`` when None (pass it in watch mode).
    threshold : float, default=10.0
        Spike when the magnitude exceeds this. Calibrated on the shared real datasets
        (G1 Inspire, SO-101 ×2, Piper; 56k steps): 10 gives 0.00–0.27% events per step on
        clean data; 5 gives up to ~2% on the G1 hand dims.

    Returns
    -------
    JerkSpikes

    References
    ----------
    Hogan & Sternad (2009), "Sensitivity of smoothness measures to movement duration,
    amplitude, and arrests", J. Motor Behavior 41(6) (jerk measures and length bias).
    """
    if not threshold > 0:
        raise OptionError(f"threshold must be > 0; found {threshold}")
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    offsets = batch.offsets
    third = np.abs(_third_difference(_values(batch, column), offsets)) / pooled.jerk
    magnitude = np.fmax.reduce(third, axis=1)  # NaN only when every dim is NaN
    with np.errstate(invalid="ignore"):
        mask = magnitude > threshold
    events = _merge_events(boolean_runs(mask, offsets), max_gap_steps=2)
    lengths = batch.lengths
    centre = (events.start_step + events.stop_step - 3) // 2
    centre = np.clip(centre, 0, lengths[events.episode_position] - 1)
    count = np.bincount(events.episode_position, minlength=batch.n_episodes).astype(np.int64)
    return JerkSpikes(
        rate=count / lengths,
        count=count,
        spikes=StepRanges(events.episode_position, centre, centre + 1),
        spike_rows=offsets[events.episode_position] + centre,
        jerk_magnitude=magnitude,
        threshold=float(threshold),
    )


# -- velocity discontinuities -----------------------------------------------------------------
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
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
    threshold: float = 1.0,
) -> VelocityDiscontinuities:
    """Rate of steps whose velocity changes by more than a pooled fast speed in one step.

    v_t = Δx_t / step (per dim, step units), jump_t = ‖v_t − v_{t−1}‖ / ``pooled.speed``
    (95th percentile of ‖v‖ over the dataset). The seed's ‖Δv‖ > 0.2·max‖v‖ uses the
    episode's own maximum, which grows with episode length and is inflated by the very
    glitch it should find (one spike hides the others); on the shared clean datasets it
    flags 9–17% of steps. The pooled scale makes the per-step flag probability independent
    of episode length and of other faults in the same episode.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Used to measure ``pooled`` when that is None.
    pooled : SmoothnessScales or None, default=None
        Pooled step and speed scales; measured on ``batch`` when None.
    threshold : float, default=1.0
        Jump threshold in units of ``pooled.speed``. On the shared clean datasets 1.0 flags
        0.04–1.7% of steps (the upper end: G1 hand closures).

    Returns
    -------
    VelocityDiscontinuities

    References
    ----------
    Balasubramanian et al. (2015), J. NeuroEng. Rehabil. 12:112 (velocity-profile
    irregularity as a smoothness signature).
    """
    if not threshold > 0:
        raise OptionError(f"threshold must be > 0; found {threshold}")
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    offsets = batch.offsets
    velocity = step_diff(_values(batch, column), offsets) / pooled.step
    jump = np.sqrt(np.sum(step_diff(velocity, offsets) ** 2, axis=1)) / pooled.speed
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
