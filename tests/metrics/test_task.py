"""Task-structure kernels: gripper events, short/truncated episodes, idle spans."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given

from calibra_engine.batch import concat_batches
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics.task import (
    episode_length_flags,
    gripper_channel,
    gripper_events,
    gripper_scale,
    idle_segments,
    truncated,
)
from tests.metrics.production import IDLE
from tests.strategies import batch_from_episodes, batch_scales, episode_batches


def _gripper_batch(grips, *, name="gripper.pos"):
    actions = [np.stack([np.linspace(0, 1, len(g)), g], axis=1) for g in grips]
    return batch_from_episodes(actions, fps_hz=10.0, action_names=("x", name))


def test_gripper_grasps_with_hysteresis_and_contact_density():
    # open(0) 10 steps, closed(1) 5, open 5, closed 5, open 5 → 2 grasps, 10/30 closed.
    # Noise of ±0.15 around a level never crosses the 0.4/0.6 band → no chatter.
    level = np.repeat([0.0, 1.0, 0.0, 1.0, 0.0], [10, 5, 5, 5, 5])
    noisy = level + 0.15 * np.tile([1.0, -1.0], 15)
    events = gripper_events(_gripper_batch([noisy]))
    assert events.has_gripper
    assert events.gripper_name == "gripper.pos"
    assert events.n_grasp_events.tolist() == [2]
    assert events.grasp_event_rate[0] == pytest.approx(2 / 3.0)  # 30 steps at 10 Hz = 3 s
    assert events.contact_density[0] == pytest.approx(10 / 30)
    assert events.closed.start_step.tolist() == [10, 20]


def test_inverted_gripper_convention_gives_the_same_events():
    level = np.repeat([0.0, 1.0, 0.0], [20, 5, 5])
    normal = gripper_events(_gripper_batch([level]))
    inverted = gripper_events(_gripper_batch([1.0 - level]))  # closed = low values
    assert normal.n_grasp_events.tolist() == inverted.n_grasp_events.tolist() == [1]
    assert inverted.contact_density[0] == pytest.approx(5 / 30)


def test_no_gripper_gives_nan_and_flag():
    batch = batch_from_episodes([np.zeros((5, 2))], action_names=("a", "b"))
    events = gripper_events(batch)
    assert not events.has_gripper
    assert np.isnan(events.contact_density).all()
    assert events.n_grasp_events.tolist() == [-1]


def test_explicit_gripper_channel_errors_name_what_exists():
    batch = batch_from_episodes([np.zeros((5, 2))], action_names=("a", "b"))
    with pytest.raises(SchemaError, match=r"'claw'.*action names \['a', 'b'\]"):
        gripper_channel(batch, gripper="claw")
    with pytest.raises(SchemaError, match=r"expected gripper action dim in 0\.\.1; found 5"):
        gripper_channel(batch, gripper=5)


def _reference_grasps(closedness):
    state = closedness[0] >= 0.5
    n_grasps, closed_steps = 0, 0
    for c in closedness[1:]:
        new = True if c >= 0.6 else False if c <= 0.4 else state
        n_grasps += int(new and not state)
        state = new
    closed_steps = int(np.sum(closedness > 0.5))
    return n_grasps, closed_steps / np.sum(np.isfinite(closedness))


@given(episode_batches(max_length=60, with_gripper=True))
def test_gripper_events_match_reference_loop(batch):
    pooled = gripper_scale(batch.extras["gripper"][:, 0].astype(np.float64))
    events = gripper_events(batch, pooled=pooled)
    for e in range(batch.n_episodes):
        g = batch.extras["gripper"][batch.episode_rows(e), 0].astype(np.float64)
        c = np.clip((g - pooled.low) / (pooled.high - pooled.low), 0, 1)
        c = c if pooled.closed_is_high else 1 - c
        n_grasps, density = _reference_grasps(c)
        assert events.n_grasp_events[e] == n_grasps
        assert events.contact_density[e] == pytest.approx(density)


def test_short_episodes_use_tukey_lower_fence():
    lengths = np.array([100, 100, 100, 100, 10])
    # Q1 = Q3 = 100 → IQR 0, floored at one step: fence 98.5, only the 10-step one is short.
    short, fence = episode_length_flags(lengths)
    assert fence == 98.5
    assert short.tolist() == [False, False, False, False, True]


def test_short_fence_iqr_is_floored_at_one_step():
    # fixed horizon: a one-step-shorter episode is within the length resolution, not short
    short, fence = episode_length_flags(np.array([200] * 9 + [199]))
    assert fence == 198.5 and not short.any()
    # a spread above one step is used as is: Q1 = 10, Q3 = 14, fence 4
    short, fence = episode_length_flags(np.array([10, 10, 14, 14, 3]))
    assert fence == 4.0 and short.tolist() == [False] * 4 + [True]


def test_truncated_needs_short_and_far_final_state():
    reach = [np.linspace(0, 1, 50)[:, None] * [1.0, 2.0] for _ in range(6)]
    cut = np.linspace(0, 0.3, 15)[:, None] * [1.0, 2.0]  # stops 70% of the way
    early = reach[0][:15]  # short too, but we mark it short and give it the normal end
    early = np.concatenate([early[:-1], reach[0][-1:]])
    batch = batch_from_episodes([*reach, cut, early])
    short, _ = episode_length_flags(batch.lengths)
    assert short.tolist() == [False] * 6 + [True, True]
    result = truncated(batch, short=short)
    assert result.truncated.tolist() == [False] * 6 + [True, False]
    assert result.final_distance[:6] == pytest.approx([0.0] * 6, abs=1e-6)
    np.testing.assert_allclose(result.reference_final, [1.0, 2.0], rtol=1e-6)


def test_truncated_checks_short_shape():
    batch = batch_from_episodes([np.zeros((3, 1))])
    with pytest.raises(SchemaError, match=r"short must have shape \(1,\); found \(2,\)"):
        truncated(batch, short=np.array([True, False]))


def test_idle_start_and_end_steps():
    # still for 5 steps, moves from step 5 to 14, still for 6 steps (21 steps total).
    x = np.concatenate([np.zeros(5), np.arange(1.0, 11.0), np.full(6, 10.0)])
    idle = idle_segments(batch_from_episodes([x, np.ones(4)], fps_hz=10.0), **IDLE)
    # first moving interval is 4→5, so steps 0..3 are trimmable (step 4 starts the motion);
    # last moving interval is 13→14, so steps 15..20 (6) are trimmable.
    assert idle.idle_start_steps.tolist() == [4, 4]  # never-moving episode: all 4 steps
    assert idle.idle_end_steps.tolist() == [6, 0]
    assert idle.idle_start_s[0] == pytest.approx(0.4)
    assert (idle.idle_end.start_step[0], idle.idle_end.stop_step[0]) == (15, 21)
    assert idle.idle_start.episode_position.tolist() == [0, 1]


def test_idle_threshold_must_be_non_negative():
    with pytest.raises(OptionError, match="speed_threshold must be ≥ 0; found -1"):
        idle_segments(batch_from_episodes([np.zeros(3)]), speed_threshold=-1)


@given(episode_batches(max_length=50, non_finite=True))
def test_idle_matches_reference_loop(batch):
    scales = batch_scales(batch)
    idle = idle_segments(batch, scales=scales, **IDLE)
    for e in range(batch.n_episodes):
        x = batch.action[batch.episode_rows(e)].astype(np.float64)
        x[~np.isfinite(x)] = np.nan
        speed = np.linalg.norm(np.diff(x, axis=0) / scales.action_step, axis=1)
        moving = [k + 1 for k, s in enumerate(speed) if s >= 1.0]
        if not moving:
            assert (idle.idle_start_steps[e], idle.idle_end_steps[e]) == (len(x), 0)
        else:
            assert idle.idle_start_steps[e] == moving[0] - 1
            assert idle.idle_end_steps[e] == len(x) - 1 - moving[-1]


@given(
    episode_batches(min_episodes=2, max_length=40, n_dims=2, with_gripper=True),
    episode_batches(max_length=40, n_dims=2, with_gripper=True, non_finite=True),
)
def test_permutation_and_concatenation(a, b):
    joined = concat_batches([a, b])
    scales = batch_scales(joined)
    pooled = gripper_scale(joined.extras["gripper"][:, 0].astype(np.float64))
    kernels = {
        "density": lambda x: gripper_events(x, scales=scales, pooled=pooled).contact_density,
        "grasps": lambda x: gripper_events(x, scales=scales, pooled=pooled).grasp_event_rate,
        "idle": lambda x: idle_segments(x, scales=scales, **IDLE).idle_start_steps,
        "idle_end": lambda x: idle_segments(x, scales=scales, **IDLE).idle_end_s,
        "final": lambda x: (
            truncated(
                x,
                short=np.ones(x.n_episodes, bool),
                scales=scales,
                reference_final=np.zeros(2),
                distance_threshold=1.0,
            ).final_distance
        ),
    }
    order = np.random.default_rng(a.n_episodes).permutation(a.n_episodes)
    for name, kernel in kernels.items():
        np.testing.assert_array_equal(
            kernel(joined), np.concatenate([kernel(a), kernel(b)]), err_msg=name
        )
        np.testing.assert_array_equal(kernel(a.select(order)), kernel(a)[order], err_msg=name)


@given(episode_batches(max_length=30, non_finite=True, with_gripper=True))
def test_non_finite_actions_never_warn(batch):
    # pytest turns warnings into errors: every kernel runs clean on NaN/inf data
    short, _ = episode_length_flags(batch.lengths)
    assert truncated(batch, short=short).truncated.shape == (batch.n_episodes,)
    assert idle_segments(batch, **IDLE).idle_start_steps.shape == (batch.n_episodes,)
    assert gripper_events(batch).contact_density.shape == (batch.n_episodes,)


def test_final_speed_matches_a_per_episode_loop_and_a_hand_value():
    from calibra_engine.metrics.scales import dataset_scales
    from calibra_engine.metrics.task import final_speed

    ramp = np.arange(10, dtype=np.float32)[:, None] * np.array([[3.0, 4.0]], np.float32)
    still = np.ones((4, 2), np.float32)
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(size=(30, 2)), axis=0).astype(np.float32)
    batch = batch_from_episodes([ramp, still, walk])
    scales = dataset_scales(batch)
    got = final_speed(batch, scales=scales, n_steps=5)
    # hand value: every interval of the ramp moves (3, 4), i.e. (3, 4) / action_step
    assert got[0] == pytest.approx(np.hypot(*(np.array([3.0, 4.0]) / scales.action_step)))
    assert got[1] == 0.0
    for position, episode in enumerate([ramp, still, walk]):
        speeds = np.linalg.norm(
            np.diff(episode.astype(np.float64), axis=0) / scales.action_step, axis=1
        )
        assert got[position] == pytest.approx(speeds[-5:].mean())
