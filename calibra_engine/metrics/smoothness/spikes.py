"""Jerk spikes per episode: the dataset rule, the episode's own rule and the suspects rule together."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics._blocks import step_diff_rows
from calibra_engine.metrics._columns import Column
from calibra_engine.metrics._segments import (
    StepRanges,
    boolean_runs,
)
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.metrics.smoothness.scales import (
    JERK_ORDER,
    LEVEL_CHANGE_JERK_STEPS,
    SmoothnessScales,
    _abs_jerk,
    smoothness_scales,
)
from calibra_engine.metrics.smoothness.spike_events import (
    JerkSpikes,
    _impulse_limits,
    _impulses,
    _merge_events,
    _shifted_or,
    jerk_thresholds,
)
from calibra_engine.metrics.smoothness.suspects import (
    _dataset_vouch,
    _gather_suspects,
    _own_scales,
    _suspect_impulses,
    _Suspects,
)


def jerk_spikes(
    batch: EpisodeBatch,
    *,
    spike_magnitude: float,
    own_steps: float,
    column: str = "action",
    scales: DatasetScales | None = None,
    pooled: SmoothnessScales | None = None,
) -> JerkSpikes:
    """Isolated jerk outliers, counted as events, against the dataset and the episode itself.

    A step is over threshold when one of these holds:

    - **dataset and own jerk**: the jerk Δ³x (of positions: pass a delta/velocity command
      through :func:`~calibra_engine.metrics.smoothness.commanded_motion` first, as the
      audit does) in *step units* (not divided by Δt³, so clock jitter cannot
      create spikes) exceeds :func:`jerk_thresholds` on some dim *and* ``spike_magnitude``
      x the episode's own median |jerk| there, *and* a level change of the episode's own
      95th-percentile moving step (2h for a step h). The first is a fixed multiple of a
      dataset-level scale (an order statistic over episodes), so a clean episode's flag
      probability per step does not depend on its length (unlike the seed's μ + 5σ of the
      episode's own jerk) nor on any single other episode; the second keeps an episode that
      simply moves a dim more than the reference has seen from reading its ordinary motion
      as spikes. A median is untouched by spikes on fewer than half of the steps (each spike
      touches 4 rows of Δ³), so an episode that is mostly spikes cannot hide them in its own
      scale.
    - **own motion**: a one-sample out-and-back (:func:`impulse_heights`) exceeds
      ``own_steps`` x the episode's 95th-percentile moving step on that dim (floored at one
      quantum; a clean out-and-back never exceeds the episode's largest step).
    - **own motion, suspects left out**: an out-and-back that nothing vouches for (above
      ``own_steps`` x both the dataset's fast step — the median of the *other* episodes'
      95th-percentile moving steps, ``pooled.episode_large_steps`` — and the episode's
      largest monotone step) exceeds ``own_steps`` x the episode's 95th-percentile moving step
      measured without every such suspect's two steps, where those are at most half the dim's
      moving steps (:func:`_suspect_impulses`). Three impulses on a dim that moves in 30
      steps are otherwise its own 95th percentile (SO-101 bimanual).

    An impulse of height h at step i gives Δ³ = h, −3h, 3h, −h at steps i..i+3; runs of
    over-threshold steps at most 2 apart merge into one event whose centre
    ``(start + stop − 3) // 2`` is i (and the jump step for a level shift).

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to score.
    spike_magnitude : float
        Dataset criterion: multiple of the pooled jerk (claim ``smoothness.jerk_spike_rate``
        parameter ``spike_magnitude``).
    own_steps : float
        Own-motion criterion: multiple of the episode's 95th-percentile moving step (parameter
        ``impulse_own_steps``).
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Used to measure ``pooled`` when that is None.
    pooled : SmoothnessScales or None, default=None
        Pooled jerk scale; measured on ``batch`` when None (pass it in watch mode).

    Returns
    -------
    JerkSpikes

    Raises
    ------
    OptionError
        A threshold is not positive.

    References
    ----------
    Hogan & Sternad (2009), "Sensitivity of smoothness measures to movement duration,
    amplitude, and arrests", J. Motor Behavior 41(6) (jerk measures and length bias);
    Hampel (1974), JASA 69 (bounded influence of medians).
    """
    if not (spike_magnitude > 0 and own_steps > 0):
        raise OptionError(
            f"spike_magnitude and own_steps must be > 0; found {spike_magnitude}, {own_steps}"
        )
    pooled = smoothness_scales(batch, column=column, scales=scales) if pooled is None else pooled
    values = Column(batch, column)
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    own_jerk, own_step = _own_scales(batch, values, column, noise)
    with np.errstate(invalid="ignore", divide="ignore"):
        own_jerk = np.fmax(
            own_jerk, LEVEL_CHANGE_JERK_STEPS * np.nan_to_num(own_step) / spike_magnitude
        )
        dataset_scale = (
            jerk_thresholds(pooled, spike_magnitude=spike_magnitude)[None, :] / spike_magnitude
        )
        jerk_scale = np.fmax(dataset_scale, own_jerk).T  # (d, N): per step, its episode's column
    impulse_limit = _impulse_limits(pooled, own_steps, own_step).T
    dataset_vouch = _dataset_vouch(pooled, own_steps)
    found = _Suspects.empty(batch.n_episodes, values.n_dims)
    magnitude = np.empty(batch.n_steps)
    impulse = np.empty(batch.n_steps, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            jerk = _abs_jerk(first, block.offsets)
            np.divide(
                jerk, np.repeat(jerk_scale[:, block.episodes], block.lengths, axis=1), out=jerk
            )
            magnitude[block.rows] = np.fmax.reduce(jerk, axis=0)  # NaN only if every dim is
            limit = np.repeat(impulse_limit[:, block.episodes], block.lengths, axis=1)
            impulse[block.rows] = _impulses(first, limit)
            _gather_suspects(first, block, pooled, own_steps, dataset_vouch, own_step, found)
    impulse[_suspect_impulses(batch, pooled, own_steps, found)] = True
    return _spike_events(batch, magnitude, impulse, spike_magnitude)


def _spike_events(
    batch: EpisodeBatch, magnitude: NDArray, impulse: NDArray, spike_magnitude: float
) -> JerkSpikes:
    """Merge over-threshold steps into events centred on the impulse step (see jerk_spikes)."""
    offsets = batch.offsets
    with np.errstate(invalid="ignore"):
        mask = (magnitude > spike_magnitude) | _shifted_or(
            impulse, batch.step_in_episode, JERK_ORDER
        )
    events = _merge_events(boolean_runs(mask, offsets), max_gap_steps=2)
    lengths = batch.lengths
    centre = (events.start_step + events.stop_step - JERK_ORDER) // 2
    centre = np.clip(centre, 0, lengths[events.episode_position] - 1)
    count = np.bincount(events.episode_position, minlength=batch.n_episodes).astype(np.int64)
    return JerkSpikes(
        rate=count / lengths,
        count=count,
        spikes=StepRanges(events.episode_position, centre, centre + 1),
        spike_rows=offsets[events.episode_position] + centre,
        jerk_magnitude=magnitude,
        threshold=float(spike_magnitude),
    )
