"""Timestamps from a coarse clock: every one a multiple of the clock's tick."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.audit import audit_batch
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from calibra_engine.metrics.clock import RepeatedStamps, clock_grid, repeated_stamps
from tests.strategies import batch_from_episodes


def _stamped(fps_hz, clock_s=None, jitter=0.0, n_episodes=6, n_steps=120, seed=0):
    rng = np.random.default_rng(seed)
    actions, stamps = [], []
    for _ in range(n_episodes):
        actions.append(np.cumsum(rng.normal(0, 0.01, (n_steps, 3)), axis=0))
        t = 12.5 + np.arange(n_steps) / fps_hz + rng.normal(0, jitter / fps_hz, n_steps)
        stamps.append(np.sort(t) if clock_s is None else np.round(t / clock_s) * clock_s)
    return batch_from_episodes(actions, timestamps_s=stamps, fps_hz=fps_hz)


def test_30_fps_on_a_10_ms_clock_steps_30_and_40_ms():
    grid = clock_grid(_stamped(30.0, 0.01), 1 / 30)
    assert grid.resolution_s == pytest.approx(0.01)
    assert grid.intervals_s == pytest.approx((0.03, 0.04))


def test_regular_float32_stamps_and_continuous_jitter_show_no_grid():
    exact = _stamped(30.0)  # frame_index / fps (as LeRobot writes it), float32 rounding
    exact = batch_from_episodes(
        [exact.action[s:e] for s, e in zip(exact.offsets[:-1], exact.offsets[1:], strict=True)],
        timestamps_s=[np.float32(np.arange(120) / 30.0).astype(np.float64)] * 6,
    )
    assert not clock_grid(exact, 1 / 30).coarse
    assert not clock_grid(_stamped(30.0, jitter=0.05), 1 / 30).coarse
    assert not clock_grid(_stamped(30.0, clock_s=1e-6, jitter=0.05), 1 / 30).coarse


@settings(max_examples=50, deadline=None)
@given(st.floats(5.0, 120.0), st.sampled_from([1e-3, 1e-2, 1 / 64, 0.02]), st.integers(0, 99))
def test_a_clock_tick_of_at_least_1_percent_of_the_step_is_found(fps_hz, clock_s, seed):
    step = 1 / fps_hz
    if (
        not 0.01 * step <= clock_s < 0.5 * step
        or abs(step / clock_s - round(step / clock_s)) < 0.01
    ):
        return  # finer than 1%, or the step a whole number of ticks (then no rounding shows)
    grid = clock_grid(_stamped(fps_hz, clock_s, seed=seed), step)
    assert grid.resolution_s == pytest.approx(clock_s, rel=1e-3)


@pytest.mark.parametrize("driver", ["memory", "streamed"])
def test_the_report_names_the_clock_and_keeps_the_jitter_verdict(driver):
    batch = _stamped(30.0, 0.01)
    audit = (
        audit_batch if driver == "memory" else lambda b, **k: audit_streaming(BatchSource(b), **k)
    )
    report = audit(batch, n_resamples=20)
    notes = [w for w in report.dataset["warnings"] if "multiple of 10 ms" in w]
    assert len(notes) == 1 and "30, 40 ms" in notes[0]
    assert all(any(f.kind == "timestamp_jitter" for f in e.flags) for e in report.episodes)
    plain = audit(_stamped(30.0), n_resamples=20)
    assert not [w for w in plain.dataset["warnings"] if "multiple of" in w]


def test_dropped_frames_are_whole_steps_not_a_clock():
    batch = _stamped(30.0)
    stamps = np.round(batch.timestamp_s * 30.0) / 30.0  # exact steps ...
    keep = np.ones(batch.n_steps, bool)
    keep[[20, 21, 150, 400]] = False  # ... with frames dropped: intervals of 1, 2, 3 steps
    dropped = batch_from_episodes(
        [
            batch.action[s:e][keep[s:e]]
            for s, e in zip(batch.offsets[:-1], batch.offsets[1:], strict=True)
        ],
        timestamps_s=[
            stamps[s:e][keep[s:e]]
            for s, e in zip(batch.offsets[:-1], batch.offsets[1:], strict=True)
        ],
    )
    assert not clock_grid(dropped, 1 / 30).coarse


def test_frozen_and_repeated_stamps_are_counted_and_named():
    batch = _stamped(30.0)
    stamps = batch.timestamp_s.copy()
    stamps[batch.offsets[0] : batch.offsets[1]] = 0.0  # episode 0: a clock never written
    stamps[batch.offsets[2] + 5] = stamps[batch.offsets[2] + 4]  # episode 2: one repeat
    stamps[batch.offsets[3] + 7] = stamps[batch.offsets[3] + 6]
    stamps[batch.offsets[3] + 9] = stamps[batch.offsets[3] + 8]
    repeated = replace(batch, timestamp_s=stamps)
    assert repeated_stamps(repeated) == RepeatedStamps(1, 3, 2)
    notes = audit_batch(repeated, n_resamples=20).dataset["warnings"]
    assert any("of 6 episodes never change" in w for w in notes)
    assert any("3 interval(s) in 2 episode(s) repeat the previous timestamp" in w for w in notes)
    assert repeated_stamps(_stamped(30.0)) == RepeatedStamps(0, 0, 0)


def test_an_episode_whose_stamps_never_change_is_read_on_the_nominal_clock():
    from calibra_engine.metrics.smoothness import ldlj_windowed

    batch = _stamped(30.0)
    regular = replace(batch, timestamp_s=batch.step_in_episode / 30.0)
    frozen_stamps = regular.timestamp_s.copy()
    frozen_stamps[batch.offsets[1] : batch.offsets[2]] = 0.0
    frozen = replace(batch, timestamp_s=frozen_stamps)
    expected = ldlj_windowed(regular)
    got = ldlj_windowed(frozen)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, expected, rtol=1e-12)
