"""Smoothness kernels: LDLJ goldens, jerk spikes, velocity discontinuities."""

from __future__ import annotations

import glob
import itertools

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.batch import EpisodeBatch, concat_batches, offsets_from_lengths
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics.smoothness import (
    jerk_spikes,
    jerk_thresholds,
    ldlj,
    ldlj_segments,
    ldlj_windowed,
    smoothness_scales,
    velocity_discontinuities,
)
from tests.conftest import shared_dataset
from tests.metrics.production import JUMPS, SPIKES
from tests.strategies import batch_from_episodes, batch_scales, episode_batches

LN_204_8 = -np.log(204.8)  # min-jerk: ∫(60−360τ+360τ²)² dτ = 720, v_peak = 1.875 → 720/1.875²


def _gaussian_position() -> np.ndarray:
    t = np.arange(-1, 1, 0.01)  # 200 samples at 100 Hz
    return np.cumsum(np.exp(-5 * t**2)) * 0.01


def _minimum_jerk(n_steps: int, amplitude: float = 1.0) -> np.ndarray:
    tau = np.linspace(0.0, 1.0, n_steps)
    return amplitude * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


def test_ldlj_of_gaussian_speed_profile():
    # Balasubramanian et al. 2015 code on v = exp(−5t²), t ∈ [−1, 1) at 100 Hz:
    # DLJ = −(T³/v_peak²) Σ (Δ²v/dt²)² dt with T = 200·0.01 = 2 → −335.75, LDLJ = −5.8164.
    batch = batch_from_episodes([_gaussian_position()], fps_hz=100.0)
    assert ldlj(batch)[0] == pytest.approx(-5.8164, abs=0.02)
    assert ldlj(batch)[0] == pytest.approx(-np.log(335.75), abs=0.002)


@given(st.floats(1e-3, 1e3), st.floats(1.0, 10.0))
def test_ldlj_of_minimum_jerk_is_scale_free(amplitude, duration_s):
    # float64 kernel: float32 rounding swamps Δ³x at 1 kHz (see ldlj_segments Notes).
    n_steps = round(duration_s * 1000) + 1
    x = _minimum_jerk(n_steps, amplitude)[:, None]
    time_s = np.linspace(0.0, duration_s, n_steps)
    value = ldlj_segments(x, time_s, np.array([0, n_steps]))[0]
    # finite-difference edge loss is O(1/n): 0.007 at 1 s, smaller for longer reaches
    assert value == pytest.approx(LN_204_8, abs=0.01)
    scaled = ldlj_segments(x * 7.0, time_s * 3.0, np.array([0, n_steps]))[0]
    assert scaled == pytest.approx(value, rel=1e-6)  # float64 Δ³ rounding at 10k steps


def test_ldlj_is_amplitude_free_through_the_batch():
    x = _gaussian_position()
    small = ldlj(batch_from_episodes([x], fps_hz=100.0))[0]
    big = ldlj(batch_from_episodes([x * 1000.0], fps_hz=100.0))[0]
    assert big == pytest.approx(small, abs=1e-4)  # float32 rounding only


def test_windowed_ldlj_scores_each_sub_movement():
    # Three identical 2 s Gaussian-speed reaches back to back: every 2 s window is exactly
    # the golden reach (offsets do not change derivatives), so the median is −5.816 while
    # the whole-episode value falls with the number of sub-movements.
    bell = _gaussian_position()
    x = np.concatenate([bell, bell[-1] + bell, 2 * bell[-1] + bell])
    batch = batch_from_episodes([x], fps_hz=100.0)
    assert ldlj_windowed(batch, window_s=2.0)[0] == pytest.approx(-5.8164, abs=0.02)
    assert ldlj(batch, window_s=2.0)[0] == ldlj_windowed(batch, window_s=2.0)[0]
    assert ldlj(batch)[0] < -7.0


def test_ldlj_needs_four_moving_steps():
    batch = batch_from_episodes([np.arange(3.0), np.ones(10), np.arange(10.0) ** 2])
    out = ldlj(batch)
    assert np.isnan(out[0])  # 3 steps: no jerk sample
    assert np.isnan(out[1])  # never moves: v_peak = 0
    assert np.isfinite(out[2])


def _reference_ldlj(values, time_s):
    v = np.diff(values, axis=0) / np.diff(time_s)[:, None]
    tv = 0.5 * (time_s[1:] + time_s[:-1])
    a = np.diff(v, axis=0) / np.diff(tv)[:, None]
    ta = 0.5 * (tv[1:] + tv[:-1])
    j = np.diff(a, axis=0) / np.diff(ta)[:, None]
    if len(j) == 0:
        return np.nan
    integral = np.sum(np.sum(j**2, axis=1) * np.diff(ta))
    duration = len(values) * np.mean(np.diff(time_s))
    peak = np.max(np.linalg.norm(v, axis=1))
    return -np.log(duration**3 / peak**2 * integral)


@given(episode_batches(min_length=4, max_length=80, jitter_rate=0.2))
def test_ldlj_matches_reference_loop(batch):
    scales = batch_scales(batch)
    x = batch.action / scales.action_range
    expected = [
        _reference_ldlj(x[batch.episode_rows(e)], batch.timestamp_s[batch.episode_rows(e)])
        for e in range(batch.n_episodes)
    ]
    np.testing.assert_allclose(ldlj(batch, scales=scales), expected, rtol=1e-9)


@given(episode_batches(min_length=1, max_length=150))
def test_windowed_ldlj_matches_reference_loop(batch):
    scales = batch_scales(batch)
    x = batch.action / scales.action_range
    w = round(1.0 / scales.nominal_dt_s)  # 1 s windows = 30 steps
    expected = []
    for e in range(batch.n_episodes):
        rows = batch.episode_rows(e)
        n_windows = max(len(x[rows]) // w, 1)
        bounds = [i * w for i in range(n_windows)] + [len(x[rows])]
        values = [
            _reference_ldlj(x[rows][lo:hi], batch.timestamp_s[rows][lo:hi])
            for lo, hi in itertools.pairwise(bounds)
        ]
        values = [v for v in values if np.isfinite(v)]
        expected.append(np.median(values) if values else np.nan)
    got = ldlj_windowed(batch, scales=scales, window_s=1.0)
    np.testing.assert_allclose(got, expected, rtol=1e-9)


def _smooth(n_steps: int) -> np.ndarray:
    phase = np.linspace(0.0, 1.0, n_steps)
    return np.stack([np.sin(2 * np.pi * phase), 3 * np.cos(np.pi * phase)], axis=1)


def test_isolated_impulse_is_one_spike_at_its_step():
    clean = _smooth(200)
    spiked = clean.copy()
    spiked[120, 1] += 0.5  # ≈ 10× the dim's median step (0.047)
    batch = batch_from_episodes([clean, spiked])
    spikes = jerk_spikes(batch, **SPIKES)
    assert spikes.count.tolist() == [0, 1]
    assert spikes.spikes.episode_position.tolist() == [1]
    assert spikes.spikes.start_step.tolist() == [120]
    assert spikes.spike_rows.tolist() == [200 + 120]
    assert spikes.rate[1] == pytest.approx(1 / 200)


@pytest.mark.parametrize("n_steps", [50, 100, 200])
def test_smooth_motion_has_no_spikes_at_any_length(n_steps):
    assert jerk_spikes(batch_from_episodes([_smooth(n_steps)]), **SPIKES).count.tolist() == [0]


def test_jittery_clock_does_not_create_spikes():
    # Step units: the timestamps never enter the jerk, so the result is identical.
    actions = _smooth(100)
    rng = np.random.default_rng(1)
    t = np.cumsum(np.abs(1 / 30 * (1 + 0.5 * rng.standard_normal(100))))
    jittery = jerk_spikes(batch_from_episodes([actions], timestamps_s=[t]), **SPIKES)
    steady = jerk_spikes(batch_from_episodes([actions]), **SPIKES)
    np.testing.assert_array_equal(jittery.jerk_magnitude, steady.jerk_magnitude)


def _lower_quantile(column, q):
    finite = np.sort(column[np.isfinite(column)])
    return finite[int(np.floor(q * (finite.size - 1)))] if finite.size else np.nan


def _others_median(column, own):
    """Median of ``column`` (finite values) with one value equal to ``own`` left out."""
    rest = [v for v in column.tolist() if np.isfinite(v)]
    if len(rest) >= 2 and own in rest:
        rest.remove(own)
    return np.median(rest) if rest else np.nan


def _reference_impulses(x, heights, steps, moving, pooled, own_steps, own, own_step):
    """Loop version of the own-motion impulse rule, suspects left out (one episode)."""
    n, d = x.shape
    table = pooled.episode_large_steps  # the other episodes' fast steps vouch (leave-one-out)
    large = [_others_median(table[:, k], own_step[k]) for k in range(d)]
    floor = np.fmax(pooled.resolution, pooled.noise)
    with np.errstate(invalid="ignore"):
        impulse = np.any(heights > own_steps * own, axis=1)
    for k in range(d):
        if not np.isfinite(pooled.step[k]):
            continue
        signed = np.zeros(n)  # steps beyond rounding, 0 elsewhere (and on row 0)
        for i in range(1, n):
            if np.isfinite(steps[i, k]) and steps[i, k] > pooled.noise[k]:
                signed[i] = x[i, k] - x[i - 1, k]
        monotone = 0.0
        for i in range(1, n):
            turns = (i + 1 < n and signed[i] * signed[i + 1] < 0) or signed[i] * signed[i - 1] < 0
            if signed[i] != 0 and not turns:
                monotone = max(monotone, abs(signed[i]))
        vouch = own_steps * max(monotone, np.nan_to_num(large[k]), floor[k])
        suspects = [i for i in range(n) if heights[i, k] > vouch]
        left = {i for t in suspects for i in (t, t + 1)}
        n_moving = int(np.sum(np.isfinite(moving[:, k])))
        if not suspects or 2 * len(left) > n_moving:
            continue
        rest = np.array([moving[i, k] for i in range(n) if i not in left])
        scale = max(np.nan_to_num(_lower_quantile(rest, 0.95)), floor[k])
        for t in suspects:
            impulse[t] |= heights[t, k] > own_steps * scale
    return impulse


def _reference_spikes(batch, pooled, threshold, own_steps):
    """Loop version of jerk_spikes: dataset/own-jerk criterion OR own-motion impulse."""
    centres = []
    base = jerk_thresholds(pooled, spike_magnitude=threshold)
    for e in range(batch.n_episodes):
        x = batch.action[batch.episode_rows(e)].astype(np.float64)
        x[~np.isfinite(x)] = np.nan
        n, d = x.shape
        d3 = np.full((n, d), np.nan)
        d3[3:] = np.abs(x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3])
        steps = np.full((n, d), np.nan)
        steps[1:] = np.abs(np.diff(x, axis=0))
        moving = np.where(steps > pooled.noise, steps, np.nan)
        own_jerk = np.array([_lower_quantile(d3[:, k], 0.5) for k in range(d)])
        own_step_jerk = np.array(
            [
                _lower_quantile(np.where(steps > pooled.noise, steps, np.nan)[:, k], 0.95)
                for k in range(d)
            ]
        )
        own_step = np.array([_lower_quantile(moving[:, k], 0.95) for k in range(d)])
        limit = np.fmax(
            base,
            threshold
            * np.fmax(np.nan_to_num(own_jerk), 2 * np.nan_to_num(own_step_jerk) / threshold),
        )
        floor = np.fmax(pooled.resolution, pooled.noise)
        own = np.fmax(np.nan_to_num(own_step), floor)
        own = np.where(np.isfinite(pooled.step), own, np.inf)
        heights = np.full((n, d), np.nan)
        for i in range(1, n - 1):
            back, fwd = x[i] - x[i - 1], x[i] - x[i + 1]
            with np.errstate(invalid="ignore"):
                heights[i] = np.where(back * fwd > 0, np.fmin(np.abs(back), np.abs(fwd)), 0.0)
                heights[i][np.isnan(back) | np.isnan(fwd)] = np.nan
        impulse = _reference_impulses(x, heights, steps, moving, pooled, own_steps, own, own_step)
        hot = [False] * n
        for i in range(n):
            row = d3[i]
            if np.any(row[np.isfinite(row)] > limit[np.isfinite(row)]):
                hot[i] = True
            if impulse[i]:
                for k in range(i, min(i + 4, n)):
                    hot[k] = True
        events, last_stop = [], -10
        for i, h in enumerate(hot):
            if not h:
                continue
            if i - last_stop > 2 or not events:
                events.append([i, i + 1])
            else:
                events[-1][1] = i + 1
            last_stop = i + 1
        centres += [(e, min(max((lo + hi - 3) // 2, 0), len(x) - 1)) for lo, hi in events]
    return centres


@given(episode_batches(max_length=60, non_finite=True), st.floats(0.5, 3.0))
def test_jerk_spikes_match_reference_loop(batch, threshold):
    pooled = smoothness_scales(batch, scales=batch_scales(batch))
    spikes = jerk_spikes(
        batch,
        pooled=pooled,
        spike_magnitude=threshold,
        **{k: v for k, v in SPIKES.items() if k not in ("spike_magnitude",)},
    )
    got = list(
        zip(spikes.spikes.episode_position.tolist(), spikes.spikes.start_step.tolist(), strict=True)
    )
    assert got == _reference_spikes(batch, pooled, threshold, SPIKES["own_steps"])
    np.testing.assert_array_equal(
        spikes.count, np.bincount([e for e, _ in got], minlength=batch.n_episodes)
    )


def test_velocity_jump_is_flagged_and_smooth_motion_is_not():
    # Steps of 0.1 with one step of 1.0 at step 51: v = 1 except 10 there (step units), so
    # Δv = 9 at steps 51 and 52 against a fast speed (own p95 of ‖v‖) of 1 → 9 > 6. The
    # sine's Δv is a small fraction of its own speed.
    steps = np.full(99, 0.1)
    steps[50] = 1.0
    x = np.concatenate([[0.0], np.cumsum(steps)])
    result = velocity_discontinuities(batch_from_episodes([x]), **JUMPS)
    assert result.count.tolist() == [2]
    assert (result.ranges.start_step[0], result.ranges.stop_step[0]) == (51, 53)
    assert result.rate[0] == pytest.approx(2 / 98)  # 100 steps → 98 step pairs
    smooth = velocity_discontinuities(batch_from_episodes([_smooth(100)[:, 0]]), **JUMPS)
    assert smooth.count.tolist() == [0]


@given(episode_batches(max_length=50, non_finite=True), st.floats(0.05, 2.0))
def test_velocity_discontinuities_match_reference_loop(batch, threshold):
    pooled = smoothness_scales(batch, scales=batch_scales(batch))
    result = velocity_discontinuities(batch, pooled=pooled, jump_speed=threshold)
    for e in range(batch.n_episodes):
        x = batch.action[batch.episode_rows(e)].astype(np.float64)
        x[~np.isfinite(x)] = np.nan
        v = np.diff(x, axis=0) / pooled.velocity_step
        own_speed = _lower_quantile(np.linalg.norm(v, axis=1), 0.95)
        scale = max(pooled.speed, 0.0 if np.isnan(own_speed) else own_speed)
        jump = np.linalg.norm(np.diff(v, axis=0), axis=1) / scale
        finite = jump[np.isfinite(jump)]
        assert result.count[e] == np.sum(finite > threshold)
        if finite.size:
            assert result.rate[e] == pytest.approx(np.mean(finite > threshold))
        else:
            assert np.isnan(result.rate[e])


@given(
    episode_batches(min_episodes=2, max_length=70, n_dims=3, non_finite=True),
    episode_batches(max_length=70, n_dims=3),
)
def test_permutation_and_concatenation(a, b):
    joined = concat_batches([a, b])
    scales = batch_scales(joined)
    pooled = smoothness_scales(joined, scales=scales)
    kernels = {
        "ldlj": lambda x: ldlj(x, scales=scales),
        "ldlj_windowed": lambda x: ldlj_windowed(x, scales=scales, window_s=1.0),
        "spikes": lambda x: jerk_spikes(x, pooled=pooled, **SPIKES).rate,
        "velocity": lambda x: velocity_discontinuities(x, pooled=pooled, **JUMPS).rate,
    }
    order = np.random.default_rng(a.n_episodes).permutation(a.n_episodes)
    for name, kernel in kernels.items():
        expected = np.concatenate([kernel(a), kernel(b)])
        np.testing.assert_array_equal(kernel(joined), expected, err_msg=name)
        np.testing.assert_array_equal(kernel(a.select(order)), kernel(a)[order], err_msg=name)


def test_a_fixed_reference_scores_an_episode_alike_in_any_batch():
    # found by hypothesis in test_permutation_and_concatenation: when per-episode order
    # statistics went through a key map built from the column's extremes and the episode's
    # position, episode b's own 95th-percentile step was 3.6e-15 lower alone than inside
    # ``joined``, so alone it no longer matched its own entry in the reference (the suspects
    # rule leaves that entry out by value) and was vouched for by the plain median
    inf = np.inf
    a = batch_from_episodes(
        [
            np.array([[-0.0421666, inf, 8.625737]]),
            np.array([[-0.6168692, -0.35251364, 0.10627471], [0.25764385, -0.6676401, 0.2067964]]),
        ]
    )
    b = batch_from_episodes(
        [
            np.array(
                [
                    [2.78705, 0.66173023, 0.08968735],
                    [11.24801, 0.7880041, -0.0598261],
                    [3.6981692, 0.9574713, 0.15672551],
                    [-8.573543, 1.06854, 0.5467339],
                    [-7.605211, 1.0455792, 0.7472412],
                ]
            )
        ]
    )
    joined = concat_batches([a, b])
    pooled = smoothness_scales(joined, scales=batch_scales(joined))
    in_joined = jerk_spikes(joined, pooled=pooled, **SPIKES).rate[2]
    alone = jerk_spikes(b, pooled=pooled, **SPIKES).rate[0]
    assert in_joined == alone


def test_options_and_columns_are_validated():
    batch = batch_from_episodes([_smooth(20)])
    with pytest.raises(OptionError, match="window_s must be > 0 seconds; found 0"):
        ldlj_windowed(batch, window_s=0)
    with pytest.raises(OptionError, match="spike_magnitude and own_steps must be > 0"):
        jerk_spikes(
            batch,
            spike_magnitude=-1,
            **{k: v for k, v in SPIKES.items() if k not in ("spike_magnitude",)},
        )
    with pytest.raises(SchemaError, match="expected a per-step column 'force'"):
        ldlj(batch, column="force")


@pytest.mark.real_data
def test_real_g1_teleop_has_few_jerk_spikes():
    root = shared_dataset("g1_inspire_lerobot")
    files = sorted(glob.glob(str(root / "data" / "chunk-000" / "episode_*.parquet")))
    columns = [pq.read_table(f, columns=["action"]).column(0).combine_chunks() for f in files]
    actions = [c.flatten().to_numpy().reshape(len(c), -1) for c in columns]
    lengths = [len(a) for a in actions]
    batch = EpisodeBatch(
        action=np.concatenate(actions),
        state=None,
        timestamp_s=np.concatenate([np.arange(n) / 30.0 for n in lengths]),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(files)),
        fps_hz=30.0,
        timestamps_synthesized=True,
    )
    spikes = jerk_spikes(batch, **SPIKES)
    # measured 0.15% events per step (100 episodes, 35,965 steps); clean ceiling 0.5%
    assert spikes.rate.mean() < 0.005
    # fast hand closures exceed 10x the bulk jerk, yet stay below the production 30x
    assert np.nanmax(spikes.jerk_magnitude) > 10
    assert spikes.count.sum() == 0
