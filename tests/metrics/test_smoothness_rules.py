"""The #11 smoothness rules: confident dataset scales, suspects left out, velocity commands."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.batch import DatasetSource
from calibra_engine.metrics.impulses import median_rank, median_upper_bound
from calibra_engine.metrics.scales import episode_quantile, moving_steps
from calibra_engine.metrics.smoothness import (
    commanded_motion,
    impulse_heights,
    jerk_spikes,
    smoothness_scales,
)
from tests.metrics.production import SPIKES
from tests.strategies import batch_from_episodes, batch_scales


@pytest.mark.parametrize(("n", "rank"), [(1, 0), (4, 3), (9, 6), (14, 8), (100, 53)])
def test_median_bound_rank_is_the_binomial_quantile(n, rank):
    # P(Bin(n, 1/2) <= rank) >= 0.75 first at these ranks (scipy.stats.binom.ppf(0.75, n, .5))
    assert median_rank(n) == min(rank, n - 1)


@given(st.lists(st.floats(0, 1e3), min_size=2, max_size=60), st.floats(0, 1e6), st.data())
def test_median_bound_moves_at_most_one_rank_for_one_value(values, new, data):
    # bounded influence: replacing any one episode's statistic moves the bound by <= one rank
    column = np.sort(np.asarray(values))
    k = median_rank(column.size)
    assert median_upper_bound(column[:, None])[0] == column[k] >= np.median(column)
    changed = column.copy()
    changed[data.draw(st.integers(0, column.size - 1))] = new
    moved = median_upper_bound(changed[:, None])[0]
    high = column[k + 1] if k + 1 < column.size else max(column[-1], new)  # rank n: the new max
    assert column[max(k - 1, 0)] <= moved <= high


def test_median_bound_ignores_nan_and_keeps_empty_columns_nan():
    per_episode = np.array([[1.0, np.nan], [2.0, np.nan], [3.0, np.nan], [4.0, np.nan]])
    np.testing.assert_array_equal(median_upper_bound(per_episode), [4.0, np.nan])


def _sparse_ticks(n_steps, seed):
    """A quantized dim that holds still and moves by 1-3 ticks now and then (a still arm)."""
    rng = np.random.default_rng(seed)
    steps = np.zeros(n_steps)
    moves = rng.choice(np.arange(1, n_steps), size=30, replace=False)
    steps[moves] = rng.choice([-3, -2, -1, 1, 2, 3], size=30)
    return 2048 + np.cumsum(steps)


def _bimanual_like(n_episodes=20, n_steps=280):
    t = np.linspace(0, 2 * np.pi, n_steps)
    episodes = []
    for e in range(n_episodes):
        arm = np.round(400 * np.sin(t + 0.1 * e))  # a moving joint, in ticks
        episodes.append(np.stack([arm, _sparse_ticks(n_steps, e)], axis=1))
    return episodes


def test_three_impulses_on_a_sparse_dim_are_found_with_the_suspects_left_out():
    # so101_bimanual_cloth: impulses of 3x the episode's largest step on a dim that moves in
    # ~30 steps make 6 of its ~36 moving steps, so they *are* its 95th-percentile step
    episodes = _bimanual_like()
    spiky = episodes[5].copy()
    largest = np.abs(np.diff(spiky[:, 1])).max()
    for row, sign in ((60, 1), (140, -1), (220, 1)):
        spiky[row, 1] += sign * 3 * largest
    episodes[5] = spiky
    batch = batch_from_episodes(episodes)
    pooled = smoothness_scales(batch, scales=batch_scales(batch))
    own_p95 = episode_quantile(
        moving_steps(batch.action.astype(np.float64), batch.offsets, pooled.noise),
        batch.offsets,
        0.95,
    )[5, 1]
    assert 3 * largest <= SPIKES["own_steps"] * own_p95  # the plain own scale hides them
    spikes = jerk_spikes(batch, pooled=pooled, **SPIKES)
    assert spikes.count[5] == 3
    assert sorted(spikes.spikes.start_step[spikes.spikes.episode_position == 5]) == [60, 140, 220]
    assert spikes.count.sum() == 3  # the clean episodes stay clean


def test_out_and_backs_that_are_how_a_dim_moves_are_never_left_out():
    # sensor noise: nearly every step reverses, so out-and-backs are most of the motion; one
    # episode twice as noisy as the others is noisier, not spiky
    rng = np.random.default_rng(3)
    episodes = [rng.normal(0, 0.01, (200, 2)) for _ in range(12)]
    episodes[4] = episodes[4] * 2.0
    batch = batch_from_episodes(episodes)
    assert jerk_spikes(batch, **SPIKES).count.sum() == 0


def test_a_dim_holding_still_most_of_the_time_keeps_its_jerk_scale():
    # the jerk scale measures how a dim moves when it moves, not how often: padding every
    # episode with a still hold leaves it unchanged
    t = np.linspace(0, 1, 60)
    reach = [np.sin(np.pi * t * (1 + 0.05 * e)) for e in range(9)]
    held = [np.concatenate([r, np.full(240, r[-1])]) for r in reach]
    moving = smoothness_scales(batch := batch_from_episodes(reach), scales=batch_scales(batch))
    padded = smoothness_scales(batch := batch_from_episodes(held), scales=batch_scales(batch))
    np.testing.assert_allclose(padded.jerk, moving.jerk, rtol=0.25)
    assert padded.jerk[0] > 0


def test_velocity_unit_is_the_bounded_median_of_each_episodes_median_step():
    episodes = _bimanual_like(n_episodes=9)
    batch = batch_from_episodes(episodes)
    scales = batch_scales(batch)
    pooled = smoothness_scales(batch, scales=scales)
    typical = episode_quantile(
        moving_steps(batch.action.astype(np.float64), batch.offsets, pooled.noise),
        batch.offsets,
        0.5,
    )
    expected = np.fmax(median_upper_bound(typical), scales.action_step)
    np.testing.assert_array_equal(pooled.velocity_step, expected)
    assert np.all(pooled.velocity_step >= pooled.step)


def _delta(batch):
    return replace(batch, source=DatasetSource("hdf5", "<test>", control="delta"))


def _differenced(episodes):
    """Per-step deltas whose running sum is each episode again: d_0 = x_0, d_t = x_t - x_(t-1)."""
    return [np.diff(e, axis=0, prepend=np.zeros((1, e.shape[1]))) for e in episodes]


def test_a_delta_command_is_scored_as_the_trajectory_it_commands():
    from calibra_engine.audit.episode_metrics import compute_episode_metrics

    t = np.arange(200)
    episodes = [np.stack([np.sin(t / (20 + e)), np.cos(t / 9) * 0.1], axis=1) for e in range(8)]
    position = batch_from_episodes(episodes)
    delta = _delta(batch_from_episodes(_differenced(episodes)))
    motion = commanded_motion(delta)
    assert motion.source.control == "position" and motion.state is None
    np.testing.assert_allclose(motion.action, position.action, atol=1e-6)
    assert commanded_motion(position) is position  # positions are scored as they are
    on_positions = compute_episode_metrics(position).values
    on_deltas = compute_episode_metrics(delta).values
    for name in ("jerk_spike_rate", "velocity_discontinuity_rate"):
        np.testing.assert_array_equal(on_deltas[name], on_positions[name], err_msg=name)
        assert on_deltas[name].sum() == 0
    np.testing.assert_allclose(on_deltas["ldlj"], on_positions["ldlj"], rtol=1e-4)
    # an isolated blip in the command is a jump of the commanded position: a spike there
    spiky = _differenced(episodes)
    spiky[3][120, 1] += 2.0
    spikes = jerk_spikes(commanded_motion(_delta(batch_from_episodes(spiky))), **SPIKES)
    assert spikes.count.tolist() == [0, 0, 0, 1, 0, 0, 0, 0]
    assert spikes.spikes.start_step.tolist() == [120]


def test_commanded_motion_keeps_the_gripper_target():
    # OSC/IK/joint-delta controllers take the gripper as an open/close target: not summed
    command = np.tile([0.5, -1.0], (5, 1))
    command[3:, 1] = 1.0  # close at step 3
    batch = _delta(batch_from_episodes([command], action_names=("action_0", "gripper")))
    motion = commanded_motion(batch)
    np.testing.assert_array_equal(motion.action[:, 0], [0.5, 1.0, 1.5, 2.0, 2.5])
    np.testing.assert_array_equal(motion.action[:, 1], command[:, 1])


def test_commanded_motion_keeps_a_nan_to_its_step():
    command = np.ones((6, 2))
    command[2, 0] = np.nan
    motion = commanded_motion(_delta(batch_from_episodes([command, command])))
    expected = np.array([1, 2, np.nan, 3, 4, 5])  # the NaN adds nothing to later steps
    np.testing.assert_array_equal(motion.action[:6, 0], expected)
    np.testing.assert_array_equal(motion.action[6:, 1], np.arange(1, 7))  # each episode from 0


def test_impulse_heights_are_unchanged():
    x = np.array([[0.0], [0.0], [5.0], [0.0], [1.0], [2.0]])
    heights = impulse_heights(x, np.array([0, 6]))
    np.testing.assert_array_equal(heights[:, 0], [np.nan, 0.0, 5.0, 1.0, 0.0, np.nan])


@pytest.mark.real_data
def test_robosuite_osc_delta_demos_have_no_jerk_spikes():
    # robosuite lift (OSC delta control) was WARN jerk_spikes when the third difference of
    # its delta commands was read as a jerk: scored as the trajectory they command, none
    from calibra_engine.formats import load_dataset
    from tests.conftest import shared_dataset

    root = "robosuite_v1.0.1/robosuite/models/assets/demonstrations"
    for task in ("lift", "wipe", "door"):
        batch = load_dataset(shared_dataset(f"{root}/{task}/panda/demo.hdf5"))
        assert batch.source.control in ("delta", "velocity")
        assert jerk_spikes(commanded_motion(batch), **SPIKES).count.sum() == 0, task
