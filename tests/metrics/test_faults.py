"""Fault detectors: golden cases, reference loops, invariants, length bias and real data."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.batch import EpisodeBatch, concat_batches, offsets_from_lengths
from calibra_engine.errors import OptionError
from calibra_engine.metrics.faults import (
    dead_dimensions,
    frozen_blocks,
    non_finite,
    zeroed_blocks,
)
from calibra_engine.metrics.scales import dataset_scales
from tests.conftest import shared_dataset
from tests.metrics.production import DEAD, FROZEN, ZEROED
from tests.strategies import batch_from_episodes, episode_batches, smooth_actions


def _ranges(result):
    ranges = result.ranges
    return list(
        zip(
            ranges.episode_position.tolist(),
            ranges.start_step.tolist(),
            ranges.stop_step.tolist(),
            strict=True,
        )
    )


def _smooth(seed: int, n_steps: int, n_dims: int = 3) -> np.ndarray:
    return smooth_actions(np.random.default_rng(seed), n_steps, n_dims)


# -- non-finite ---------------------------------------------------------------------------


def test_non_finite_golden():
    action = _smooth(0, 10)
    action[2, 0] = np.nan
    action[3, 2] = -np.inf
    state = np.zeros((10, 2))
    state[7, 1] = np.inf
    batch = batch_from_episodes([_smooth(1, 5), action], states=[np.zeros((5, 2)), state])
    result = non_finite(batch)
    np.testing.assert_array_equal(result.n_non_finite_steps, [0, 3])
    np.testing.assert_allclose(result.non_finite_rate, [0.0, 0.3])
    assert _ranges(result) == [(1, 2, 4), (1, 7, 8)]


@given(episode_batches(non_finite=True))
def test_non_finite_matches_reference_loop(batch):
    expected = [
        int((~np.isfinite(batch.action[batch.episode_rows(e)]).all(axis=1)).sum())
        for e in range(batch.n_episodes)
    ]
    np.testing.assert_array_equal(non_finite(batch).n_non_finite_steps, expected)


# -- frozen blocks ------------------------------------------------------------------------


def _freeze(action: np.ndarray, start: int, stop: int) -> np.ndarray:
    action = action.copy()
    action[start:stop] = action[start]
    return action


def test_frozen_golden_block_and_rate():
    frozen = _freeze(_smooth(2, 100), 30, 60)  # steps 30..59 all equal step 30
    batch = batch_from_episodes([_smooth(3, 100), frozen])
    result = frozen_blocks(batch, **FROZEN)
    assert _ranges(result) == [(1, 30, 60)]
    np.testing.assert_allclose(result.frozen_rate, [0.0, 0.3])
    np.testing.assert_array_equal(result.n_frozen_steps, [0, 30])


def test_frozen_ignores_idle_edges_and_short_pauses():
    action = _freeze(_freeze(_smooth(4, 100), 0, 30), 70, 100)  # resting at start and end
    action = _freeze(action, 40, 49)  # a 9-step pause: below the 10-step floor
    batch = batch_from_episodes([action])
    assert frozen_blocks(batch, **FROZEN).ranges.n_steps.size == 0
    assert _ranges(frozen_blocks(batch, include_edges=True, **FROZEN)) == [(0, 0, 30), (0, 70, 100)]


def test_frozen_threshold_is_the_larger_of_steps_and_fraction():
    # At 200 steps the floor is max(10, 10% of 200) = 20: a 19-step block passes, 20 flags.
    batch = batch_from_episodes(
        [_freeze(_smooth(5, 200), 50, 69), _freeze(_smooth(6, 200), 50, 70)]
    )
    np.testing.assert_allclose(frozen_blocks(batch, **FROZEN).frozen_rate, [0.0, 0.1])


@pytest.mark.parametrize("n_steps", [50, 100, 200])
def test_frozen_detection_has_no_length_bias(n_steps):
    # 40 episodes per length: all clean ones pass, all with a 20–40% mid block are flagged.
    rng = np.random.default_rng(n_steps)
    clean = [_smooth(1000 + i, n_steps) for i in range(40)]
    faulty = []
    for action in clean:
        length = round(n_steps * rng.uniform(0.2, 0.4))
        start = int(rng.integers(n_steps // 10, n_steps - length - n_steps // 10 + 1))
        faulty.append(_freeze(action, start, start + length))
    result = frozen_blocks(batch_from_episodes(clean + faulty), **FROZEN)
    flagged = result.frozen_rate > 0
    assert not flagged[:40].any()
    assert flagged[40:].all()


def _reference_frozen(batch, scales, min_steps=10, min_fraction=0.1):
    rates = []
    for e in range(batch.n_episodes):
        action = batch.action[batch.episode_rows(e)].astype(np.float64)
        n = len(action)
        frozen = np.zeros(n, dtype=bool)
        start = 0
        for t in range(1, n + 1):  # split into maximal blocks of repeated vectors
            with np.errstate(invalid="ignore"):  # inf - inf: NaN, never a repeat
                step = np.abs(action[t] - action[t - 1]) if t < n else None
            # the definition's repeat: within the float32 rounding floor, static dims always
            limit = np.where(scales.action_static, np.inf, scales.action_noise)
            same = t < n and (step <= limit).all()
            if not same:
                long_enough = t - start >= max(min_steps, np.ceil(min_fraction * n))
                if long_enough and start > 0 and t < n:
                    frozen[start:t] = True
                start = t
        rates.append(frozen.mean())
    return np.array(rates)


@given(episode_batches(max_length=80, non_finite=True), st.data())
def test_frozen_matches_reference_loop(batch, data):
    # Freeze a drawn block in each episode so the loop has something to find.
    actions = []
    for e in range(batch.n_episodes):
        action = batch.action[batch.episode_rows(e)].copy()
        start = data.draw(st.integers(0, len(action) - 1))
        stop = data.draw(st.integers(start, len(action)))
        actions.append(_freeze(action, start, stop))
    frozen_batch = batch_from_episodes(actions)
    scales = dataset_scales(frozen_batch)
    np.testing.assert_allclose(
        frozen_blocks(frozen_batch, scales=scales, **FROZEN).frozen_rate,
        _reference_frozen(frozen_batch, scales),
    )


@given(
    episode_batches(min_episodes=2, n_dims=3),
    episode_batches(n_dims=3),
    st.randoms(use_true_random=False),
)
def test_frozen_permutation_and_concat(a, b, random):
    frozen = []
    for e in range(a.n_episodes):
        action = a.action[a.episode_rows(e)]
        frozen.append(_freeze(action, len(action) // 4, len(action)))
    a = batch_from_episodes(frozen)
    both = concat_batches([a, b])
    scales = dataset_scales(both)
    whole = frozen_blocks(both, scales=scales, **FROZEN).frozen_rate
    parts = np.concatenate(
        [
            frozen_blocks(a, scales=scales, **FROZEN).frozen_rate,
            frozen_blocks(b, scales=scales, **FROZEN).frozen_rate,
        ]
    )
    np.testing.assert_array_equal(whole, parts)
    order = list(range(both.n_episodes))
    random.shuffle(order)
    np.testing.assert_array_equal(
        frozen_blocks(both.select(order), scales=scales, **FROZEN).frozen_rate, whole[order]
    )


def test_run_options_are_checked():
    batch = batch_from_episodes([_smooth(7, 20)])
    with pytest.raises(OptionError, match="min_steps must be at least 1; found 0"):
        frozen_blocks(
            batch, min_steps=0, **{k: v for k, v in FROZEN.items() if k not in ("min_steps",)}
        )
    with pytest.raises(OptionError, match=r"min_fraction must be in \[0, 1\]; found 1.5"):
        zeroed_blocks(batch, min_fraction=1.5, **ZEROED)


# -- zeroed blocks ------------------------------------------------------------------------


def test_zeroed_golden_all_dims_required():
    action = _smooth(8, 50) + 20.0
    action[10:20] = 0.0  # 10 all-zero steps
    action[30:33] = 0.0  # 3 steps: below the 5-step floor
    partly = _smooth(9, 50)
    partly[:, 0] = 0.0  # dimension 0 is always 0 (a gripper at rest): not zeroed
    batch = batch_from_episodes([action, partly])
    result = zeroed_blocks(batch, **ZEROED)
    assert _ranges(result) == [(0, 10, 20)]
    np.testing.assert_allclose(result.zeroed_rate, [0.2, 0.0])


def test_zeroed_counts_edges_and_ignores_nan():
    action = _smooth(10, 30) + 5.0
    action[:6] = 0.0
    action[6:12, 1] = np.nan
    action[6:12, [0, 2]] = 0.0
    result = zeroed_blocks(batch_from_episodes([action]), **ZEROED)
    assert _ranges(result) == [(0, 0, 6)]


@given(episode_batches(max_length=80, non_finite=True), st.data())
def test_zeroed_matches_reference_loop(batch, data):
    actions = []
    for e in range(batch.n_episodes):
        action = batch.action[batch.episode_rows(e)].copy()
        start = data.draw(st.integers(0, len(action) - 1))
        action[start : data.draw(st.integers(start, len(action)))] = 0.0
        actions.append(action)
    zero_batch = batch_from_episodes(actions)
    scales = dataset_scales(zero_batch)
    expected = []
    for action in actions:
        magnitude = np.abs(action.astype(np.float32))  # NaN is never zero
        zero = (magnitude <= 1e-6 * scales.action_range).all(axis=1)
        padded = np.concatenate([[0], zero.astype(int), [0]])
        edges = np.flatnonzero(np.diff(padded))
        lengths = edges[1::2] - edges[::2]
        expected.append(lengths[lengths >= 5].sum() / len(action))
    np.testing.assert_allclose(
        zeroed_blocks(zero_batch, scales=scales, **ZEROED).zeroed_rate, expected
    )


# -- dead dimensions ----------------------------------------------------------------------


def test_dead_dimensions_golden():
    # 10 episodes, 4 dims. dim 0 moves everywhere except episode 3 (flagged);
    # dim 1 is static in 7 of 10 (a gripper: normal); dim 2 is 5.0 everywhere (dead
    # dataset-wide, not counted per episode); dim 3 moves everywhere.
    episodes = []
    for e in range(10):
        action = _smooth(20 + e, 30, 4)
        if e == 3:
            action[:, 0] = 1.5
        if e < 7:
            action[:, 1] = 0.0
        action[:, 2] = 5.0
        episodes.append(action)
    result = dead_dimensions(batch_from_episodes(episodes), **DEAD)
    np.testing.assert_array_equal(result.n_dead_dims, [0, 0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(result.dataset_dead, [False, False, True, False])
    np.testing.assert_allclose(result.moving_rate, [0.9, 0.3, 0.0, 1.0])
    assert result.is_dead[3].tolist() == [True, False, False, False]
    assert result.is_constant[:7, 1].all() and result.is_constant[:, 2].all()


def test_dead_dimensions_ignore_non_finite_and_one_step_episodes():
    episodes = [_smooth(30 + e, 20, 2) for e in range(10)]
    episodes[0][:, 1] = 2.0
    episodes[0][5, 1] = np.nan  # constant among finite values: still constant
    episodes.append(np.array([[0.0, 0.0]]))  # one step: neither constant nor moving
    result = dead_dimensions(batch_from_episodes(episodes), **DEAD)
    assert result.is_dead[0].tolist() == [False, True]
    assert not result.is_constant[10].any()
    np.testing.assert_allclose(result.moving_rate, [1.0, 0.9])


@given(episode_batches(min_episodes=3, max_episodes=10, min_length=2), st.data())
def test_dead_dimensions_match_reference_loop(batch, data):
    actions = [batch.action[batch.episode_rows(e)].copy() for e in range(batch.n_episodes)]
    for action in actions:
        if data.draw(st.booleans()):
            action[:, data.draw(st.integers(0, action.shape[1] - 1))] = 1.0
    faulty = batch_from_episodes(actions)
    result = dead_dimensions(faulty, **DEAD)
    scales = dataset_scales(faulty)
    noise = 4 * np.spacing(np.abs(faulty.action).max(axis=0)).astype(np.float64)
    ranges = np.array([np.ptp(a.astype(np.float64), axis=0) for a in actions])
    constant, moving = ranges <= noise, ranges > noise
    typical = np.array(
        [
            np.median(ranges[moving[:, d], d]) if moving[:, d].any() else np.nan
            for d in range(ranges.shape[1])
        ]
    )
    fine = typical >= 5 * np.nan_to_num(scales.action_resolution, nan=0.0)
    dead_everywhere = np.ptp(np.concatenate(actions).astype(np.float64), axis=0) <= noise
    for e in range(len(actions)):
        others = np.delete(moving, e, axis=0).mean(axis=0)
        expected = constant[e] & ~dead_everywhere & (others >= DEAD["moving_rate_min"]) & fine
        np.testing.assert_array_equal(result.is_dead[e], expected)


# -- duplicates ---------------------------------------------------------------------------


# -- real data ----------------------------------------------------------------------------


def _load_lerobot_v21(root) -> EpisodeBatch:
    """Ad hoc reader for a LeRobot v2.1 dataset (one parquet file per episode)."""
    import pyarrow.parquet as pq

    actions, lengths = [], []
    for path in sorted(root.glob("data/chunk-*/episode_*.parquet")):
        column = pq.read_table(path, columns=["action"]).column("action").combine_chunks()
        actions.append(column.flatten().to_numpy().reshape(len(column), -1))
        lengths.append(len(column))
    action = np.concatenate(actions)
    return EpisodeBatch(
        action=action,
        state=None,
        timestamp_s=np.zeros(len(action)),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(lengths)),
        fps_hz=30.0,
    )


@pytest.fixture(scope="module")
def g1_batch() -> EpisodeBatch:
    return _load_lerobot_v21(shared_dataset("g1_inspire_lerobot"))


@pytest.mark.real_data
def test_real_g1_is_clean(g1_batch):
    assert g1_batch.n_episodes == 100
    scales = dataset_scales(g1_batch)
    assert not (frozen_blocks(g1_batch, scales=scales, **FROZEN).frozen_rate > 0).any()
    assert not (zeroed_blocks(g1_batch, scales=scales, **ZEROED).zeroed_rate > 0).any()
    assert not (dead_dimensions(g1_batch, **DEAD).n_dead_dims > 0).any()
    assert not scales.action_static.any()  # every G1 dim moves somewhere


@pytest.mark.real_data
def test_real_g1_injected_faults_are_found(g1_batch):
    scales = dataset_scales(g1_batch)
    episodes = [g1_batch.action[g1_batch.episode_rows(e)] for e in range(g1_batch.n_episodes)]
    n = len(episodes[10])
    start, stop = n // 3, n // 3 + int(0.3 * n)
    episodes[10] = _freeze(episodes[10], start, stop)
    noise = np.random.default_rng(0).normal(size=episodes[42].shape) * 0.01 * scales.action_range
    episodes.append(episodes[42] + noise)
    faulty = batch_from_episodes(episodes)
    frozen = frozen_blocks(faulty, scales=scales, **FROZEN)
    assert _ranges(frozen) == [(10, start, stop)]
    # one-ULP flicker (a float64 pipeline saved as float32) keeps the frozen block frozen
    flicker = faulty.action.copy()
    flicker[::2] = np.nextafter(flicker[::2], np.float32(np.inf))
    flickered = batch_from_episodes(
        [flicker[faulty.episode_rows(e)] for e in range(faulty.n_episodes)]
    )
    assert _ranges(frozen_blocks(flickered, scales=scales, **FROZEN)) == [(10, start, stop)]
