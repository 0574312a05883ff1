"""Angles that wrap around their circle: found per episode, read unwrapped by the smoothness checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.audit import audit_batch
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from calibra_engine.metrics.angles import ANGLE_PERIODS, angle_wraps, unwrapped_angles
from calibra_engine.metrics.smoothness import commanded_motion
from tests.strategies import batch_from_episodes

TURN = 2 * np.pi


def _wrap_centred(x, period=TURN):
    return (x + period / 2) % period - period / 2


def test_a_continuous_rotation_is_read_as_one_angle():
    # 0.3 rad per step for 60 steps is 18 rad: the stored angle crosses the cut at ±π
    # floor((18 + π) / 2π) = 3 times; unwrapped it is the rotation itself
    true = 0.3 * np.arange(60)
    batch = batch_from_episodes([_wrap_centred(true)[:, None]])
    wraps = angle_wraps(batch.action, batch.offsets)
    assert wraps.rows.size == 3 and wraps.units == ("rad",)
    assert np.allclose(wraps.turns, -TURN)
    unwrapped = unwrapped_angles(batch.action.astype(float), batch.offsets, wraps)
    assert np.allclose(unwrapped[:, 0], true, atol=1e-5)


def test_a_yaw_in_degrees_crossing_zero_on_0_to_360():
    true = 20.0 - 2.0 * np.arange(40)  # 20° down to -58°: stored as 20 ... 0, 358 ... 302
    batch = batch_from_episodes([(true % 360.0)[:, None]])
    wraps = angle_wraps(batch.action, batch.offsets)
    assert wraps.rows.size == 1 and wraps.units == ("deg",) and wraps.turns[0] == 360.0
    assert np.allclose(
        unwrapped_angles(batch.action.astype(float), batch.offsets, wraps)[:, 0], true
    )


def test_a_roll_near_pi_in_every_episode_each_keeps_its_first_value():
    rng = np.random.default_rng(0)
    rolls = [np.pi + np.cumsum(rng.normal(0, 0.02, 80)) for _ in range(4)]
    stored = [_wrap_centred(r)[:, None] for r in rolls]
    batch = batch_from_episodes(stored)
    wraps = angle_wraps(batch.action, batch.offsets)
    assert wraps.dims.tolist() == [0] and wraps.n_episodes.tolist() == [4]
    unwrapped = unwrapped_angles(batch.action.astype(float), batch.offsets, wraps)
    for roll, start in zip(rolls, batch.offsets[:-1], strict=True):
        got = unwrapped[start : start + 80, 0]
        assert np.allclose(got - roll, (got - roll)[0], atol=1e-5)  # one whole-turn offset
        assert got[0] == batch.action[start, 0]


@pytest.mark.parametrize(
    "episode",
    [
        np.tile([-1.0, 1.0], 20),  # a [-1, 1] command flipping end to end: never > π
        2048 + np.cumsum(np.full(50, 200.0)),  # servo ticks: leave both windows
        np.r_[np.linspace(-170, 170, 40), np.linspace(170, -170, 40)],  # wide but smooth, deg
        np.r_[np.full(10, -3.0), np.full(10, 0.5)],  # a 3.5 rad step lands mid-window
    ],
    ids=["unit-command", "ticks", "wide-smooth", "mid-window-jump"],
)
def test_values_that_are_not_wrapping_angles_are_left_alone(episode):
    batch = batch_from_episodes([episode[:, None], episode[::-1, None]])
    assert not angle_wraps(batch.action, batch.offsets).any
    assert commanded_motion(batch) is batch


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(sorted(ANGLE_PERIODS.values())),
    st.lists(st.integers(2, 60), min_size=1, max_size=5),
)
def test_unwrapping_a_wrapped_smooth_path_recovers_it_up_to_whole_turns(seed, period, lengths):
    rng = np.random.default_rng(seed)
    paths = [
        rng.uniform(-2, 2) * period + np.cumsum(rng.uniform(-0.2, 0.2, n) * period) for n in lengths
    ]  # steps of at most a fifth of a turn, anywhere on the line
    shift = period / 2 if seed % 2 else 0.0  # on [-P/2, P/2) or on [0, P)
    stored = [(((p + shift) % period) - shift)[:, None] for p in paths]
    batch = batch_from_episodes(stored)
    unwrapped = commanded_motion(batch).action[:, 0].astype(np.float64)
    for path, start, n in zip(paths, batch.offsets[:-1], lengths, strict=True):
        offset = unwrapped[start : start + n] - path
        turns = offset / period
        assert np.allclose(turns, np.round(turns[0]), atol=1e-4)  # one whole number of turns


def _rolls(n_episodes=8, seed=0):
    """A 3-D arm whose last dim is an end effector's roll wandering around π."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_episodes):
        arm = np.cumsum(rng.normal(0, 0.01, (120, 2)), axis=0)
        roll = np.pi + 0.3 * np.sin(np.linspace(0, 6, 120) + rng.uniform(0, 6))
        out.append(np.c_[arm, roll])
    return out


@pytest.mark.parametrize("driver", ["memory", "streamed"])
def test_a_roll_at_the_cut_audits_like_the_same_roll_stored_unwrapped(driver):
    plain = _rolls()
    cut = [np.c_[e[:, :2], _wrap_centred(e[:, 2])] for e in plain]
    names = ("x", "y", "ee_roll")

    def audit(episodes):
        batch = batch_from_episodes(episodes, action_names=names)
        if driver == "memory":
            return audit_batch(batch, n_resamples=20)
        return audit_streaming(BatchSource(batch), n_resamples=20)

    before, after = audit(plain), audit(cut)
    assert [e.verdict for e in after.episodes] == [e.verdict for e in before.episodes]
    for key in ("jerk_spike_rate", "velocity_discontinuity_rate", "idle_rate"):
        assert np.allclose(after.per_episode[key], before.per_episode[key]), key
    notes = [
        w for w in after.dataset["warnings"] if "whose value jumps where the pose does not" in w
    ]
    assert len(notes) == 1 and "ee_roll wraps at ±π (radians) in 8 of 8 episodes" in notes[0]
    assert not [w for w in before.dataset["warnings"] if "value jumps" in w]
