"""Rotation vectors and quaternions that switch to the other name of the same rotation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from calibra_engine.audit import audit_batch
from calibra_engine.metrics.angles import angle_wraps
from calibra_engine.metrics.rotations import rotation_flips, unflipped
from calibra_engine.metrics.smoothness import commanded_motion
from tests.strategies import batch_from_episodes


def _down_facing(n_steps, rng):
    """A gripper pointing down (a half turn about x) that wobbles: roll, pitch and yaw."""
    t = np.linspace(0, 1, n_steps)
    wobble = [
        a * np.sin(2 * np.pi * t * rng.uniform(0.5, 2) + rng.uniform(0, 6))
        for a in (0.25, 0.15, 0.6)
    ]
    return Rotation.from_euler("xyz", np.c_[np.pi + wobble[0], wobble[1], wobble[2]])


def _episodes(store, n_episodes=10, n_steps=150, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_episodes):
        position = np.cumsum(rng.normal(0, 0.002, (n_steps, 3)), axis=0)
        gripper = np.where(np.linspace(0, 1, n_steps) > rng.uniform(0.3, 0.6), 1.0, -1.0)
        out.append(np.c_[position, store(_down_facing(n_steps, rng)), gripper])
    return out


def _rotvec(rotation):
    return rotation.as_rotvec()  # angle in [0, π]: flips name at every pass through π


def _quaternion(rotation):
    return rotation.as_quat(canonical=True)  # w >= 0: flips sign at every pass through w = 0


def _continuous(episodes, size, other):
    """Each step on the name nearest the previous step's (a loop: the reference)."""
    out = []
    for e in episodes:
        e = e.copy()
        for t in range(1, len(e)):
            group, alt = e[t, 3 : 3 + size], other(e[t, 3 : 3 + size])
            if np.linalg.norm(alt - e[t - 1, 3 : 3 + size]) < np.linalg.norm(
                group - e[t - 1, 3 : 3 + size]
            ):
                e[t, 3 : 3 + size] = alt
        out.append(e)
    return out


def _other_rotvec(r):
    return r - 2 * np.pi * r / np.linalg.norm(r)


@pytest.mark.parametrize(
    ("store", "kind", "size", "other"),
    [(_rotvec, "rotation_vector", 3, _other_rotvec), (_quaternion, "quaternion", 4, np.negative)],
    ids=["rotation-vector", "quaternion"],
)
def test_a_down_facing_gripper_reads_as_one_continuous_rotation(store, kind, size, other):
    episodes = _episodes(store)
    batch = batch_from_episodes(episodes, fps_hz=20.0)
    flips = rotation_flips(batch.action, batch.offsets)
    assert flips.groups == ((kind, 3),) and flips.n_episodes == (10,)
    reference = np.concatenate(_continuous(episodes, size, other))
    motion = commanded_motion(batch).action
    assert np.allclose(motion, reference, atol=1e-5)
    stored = audit_batch(batch, n_resamples=20)
    smooth = audit_batch(
        batch_from_episodes(_continuous(episodes, size, other), fps_hz=20.0), n_resamples=20
    )
    assert [e.verdict for e in stored.episodes] == [e.verdict for e in smooth.episodes]
    assert stored.flag_counts() == smooth.flag_counts() == {}
    assert any("switches" in w for w in stored.dataset["warnings"])


def test_euler_angles_at_the_cut_stay_single_angles():
    # roll at ±π with pitch and yaw away from 0: each wrap is the roll's alone
    episodes = _episodes(lambda rotation: rotation.as_euler("xyz"))
    batch = batch_from_episodes(episodes, fps_hz=20.0)
    flips = rotation_flips(batch.action, batch.offsets)
    assert flips.groups == ()
    assert angle_wraps(batch.action, batch.offsets).dims.tolist() == [3]


def test_joints_and_commands_that_move_normally_have_no_rotation_groups():
    rng = np.random.default_rng(1)
    joints = [np.cumsum(rng.normal(0, 0.05, (200, 7)), axis=0) for _ in range(5)]
    commands = [np.clip(rng.normal(0, 0.4, (100, 4)), -1, 1) for _ in range(5)]  # noisy [-1, 1]
    for episodes in (joints, commands):
        batch = batch_from_episodes(episodes)
        assert rotation_flips(batch.action, batch.offsets).groups == ()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["rotation_vector", "quaternion"]))
def test_unflipping_keeps_every_rotation_and_makes_the_path_continuous(seed, kind):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.pi + np.cumsum(rng.uniform(-0.08, 0.08, 120))  # a path around the half turn
    tilt = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.01, (120, 3)), axis=0))
    rotation = tilt * Rotation.from_rotvec(angle[:, None] * axis)
    stored = rotation.as_rotvec() if kind == "rotation_vector" else rotation.as_quat(canonical=True)
    batch = batch_from_episodes([stored])
    flips = rotation_flips(batch.action, batch.offsets)
    values = unflipped(batch.action.astype(np.float64), batch.offsets, flips)
    again = (
        Rotation.from_rotvec(values) if kind == "rotation_vector" else Rotation.from_quat(values)
    )
    assert np.allclose((again * rotation.inv()).magnitude(), 0, atol=1e-4)  # the same rotations
    assert np.linalg.norm(np.diff(values, axis=0), axis=1).max() < 0.5  # and no switch left


def test_a_jump_to_zero_and_back_is_no_switch_of_names():
    # a zeroed block in a down-facing rotation-vector episode: zero has no other name
    (episode,) = _episodes(_rotvec, n_episodes=1)
    episode[40:60, 3:6] = 0.0
    batch = batch_from_episodes([episode])
    flips = rotation_flips(batch.action, batch.offsets)
    assert not np.isin([40, 60], np.concatenate(flips.rows)).any()


def test_each_episode_is_read_as_if_it_were_alone():
    # rotation vectors, quaternions, Euler angles and a zeroed block in one dataset: how one
    # episode is read (groups, flips, wraps) never depends on the others
    rotvecs, quaternions = _episodes(_rotvec, 3, seed=1), _episodes(_quaternion, 2, seed=2)
    eulers = _episodes(lambda rotation: rotation.as_euler("xyz"), 2, seed=3)
    pad = [np.c_[e, np.zeros(len(e))] for e in (*rotvecs, *eulers)]  # 8 dims, as quaternions
    mixed = [*pad[:3], *quaternions, *pad[3:]]
    mixed[1][30:50, 3:6] = 0.0
    batch = batch_from_episodes(mixed)
    together = commanded_motion(batch).action
    for position in range(batch.n_episodes):
        alone = commanded_motion(batch.select(np.array([position]))).action
        rows = slice(batch.offsets[position], batch.offsets[position + 1])
        assert np.array_equal(together[rows], alone), position


def test_the_three_drivers_read_angles_and_rotations_alike():
    from tests.audit.test_drivers import assert_same_per_episode

    rotvecs = _episodes(_rotvec, n_episodes=6, seed=4)
    eulers = _episodes(lambda rotation: rotation.as_euler("xyz"), n_episodes=6, seed=5)
    assert_same_per_episode(batch_from_episodes([*rotvecs, *eulers]))
