"""Fault injection puts spikes where a spike can exist (issue #11 bench)."""

import numpy as np

from calibra_engine.faultinject import inject


def _episode(n_steps=120, static_dims=0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 4 * np.pi, n_steps)
    moving = np.stack([np.sin(t + k) for k in range(3)], axis=1)
    still = np.full((n_steps, static_dims), 0.75)
    return np.concatenate([moving, still], axis=1).astype(np.float32), rng


def test_jerk_spikes_never_land_on_a_still_dim():
    # a still dim's "range" is float32 rounding: half of it is no spike (below the noise floor)
    action, _ = _episode(static_dims=6)
    scale = np.r_[np.ptp(action[:, :3], axis=0), np.full(6, 1e-6)]
    for seed in range(40):
        out = inject("jerk_spikes", action, np.arange(120) / 30, scale=scale, rng=seed)
        changed = np.flatnonzero(np.any(out.action != action, axis=0))
        assert changed.size and set(changed.tolist()) <= {0, 1, 2}, seed


def test_jerk_spikes_draw_as_before_where_every_dim_moves():
    action, _ = _episode()
    scale = np.ptp(action, axis=0).astype(np.float64)
    out = inject("jerk_spikes", action, np.arange(120) / 30, scale=scale, rng=7)
    rng = np.random.default_rng(7)  # the draws of the injector before moving dims were chosen
    rows = rng.choice(np.arange(5, 115), size=3, replace=False)
    dims = rng.integers(0, 3, size=3)
    signs = rng.choice([-1.0, 1.0], size=3)
    expected = action.copy()
    expected[rows, dims] += (signs * 0.5 * scale[dims]).astype(np.float32)
    np.testing.assert_array_equal(out.action, expected)


def _batch_with_state_and_gripper():
    from tests.strategies import batch_from_episodes

    rng = np.random.default_rng(3)
    actions = [np.cumsum(rng.normal(size=(60 + 5 * i, 3)), axis=0) for i in range(6)]
    states = [a[:, :2] + 0.5 for a in actions]
    grips = [np.linspace(0, 1, len(a))[:, None] for a in actions]
    return batch_from_episodes(actions, states=states, extras={"gripper": grips})


def test_inject_episodes_keeps_untouched_episodes_and_fits_every_column():
    from calibra_engine.faultinject import inject_episodes

    batch = _batch_with_state_and_gripper()
    plan = {1: "truncation", 2: "dropped_frames", 5: "exact_duplicate", 4: "jerk_spikes"}
    result = inject_episodes(batch, plan, {5: 0}, seed=7)
    out = result.batch
    assert sorted(result.injected) == sorted(plan)
    for position in (0, 3):  # untouched: every column bit-identical
        old, new = batch.episode_rows(position), out.episode_rows(position)
        np.testing.assert_array_equal(out.action[new], batch.action[old])
        np.testing.assert_array_equal(out.state[new], batch.state[old])
        np.testing.assert_array_equal(out.extras["gripper"][new], batch.extras["gripper"][old])
    assert out.lengths[1] < batch.lengths[1]  # truncation cuts the state and extras with it
    cut = out.episode_rows(1)
    np.testing.assert_array_equal(
        out.state[cut], batch.state[batch.episode_rows(1)][: out.lengths[1]]
    )
    assert out.lengths[5] == batch.lengths[0]  # a copy of another length takes its source's
    np.testing.assert_array_equal(
        out.action[out.episode_rows(5)], batch.action[batch.episode_rows(0)]
    )
    np.testing.assert_array_equal(
        out.state[out.episode_rows(5)], batch.state[batch.episode_rows(0)]
    )
    assert out.state.shape[0] == out.extras["gripper"].shape[0] == out.n_steps
    again = inject_episodes(batch, plan, {5: 0}, seed=7).batch  # seeded: reproducible
    np.testing.assert_array_equal(again.action, out.action)
