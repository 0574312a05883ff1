"""The dataset's fast step vouches for an episode's out-and-backs from the *other* episodes.

Issue #11: so101_record_test (4 episodes) rounded to whole degrees hid three impulses of 3x
an episode's largest step, because its own 95th-percentile step, which the impulses had
become, was one of the four values of the median that vouched for them.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.metrics.impulses import least_median_of_others, median_of_others
from calibra_engine.metrics.smoothness import jerk_spikes, smoothness_scales
from tests.metrics.production import SPIKES
from tests.strategies import batch_from_episodes, batch_scales

N_STEPS = 300
IMPULSE_ROWS = (60, 150, 240)


def test_median_of_others_by_hand():
    ordered = np.array(
        [[2.0, 4.0, np.nan], [2.0, np.nan, np.nan], [3.0, np.nan, np.nan], [6.0, np.nan, np.nan]]
    )
    own = np.array(
        [
            [6.0, 4.0, 1.0],
            [2.0, 5.0, np.nan],
            [3.0, np.nan, 1.0],
            [2.5, 4.0, 1.0],
            [np.nan, 4.0, 1.0],
        ]
    )
    expected = np.array(
        [
            [2.0, 4.0, np.nan],  # [2, 2, 3]; a column's only value stays; an empty one is NaN
            [3.0, 4.0, np.nan],  # [2, 3, 6]; 5 is not in the column: its plain median
            [2.0, 4.0, np.nan],  # [2, 2, 6]
            [2.5, 4.0, np.nan],  # 2.5 is no episode of the column: the plain median
            [2.5, 4.0, np.nan],  # unknown own value: the plain median
        ]
    )
    np.testing.assert_array_equal(median_of_others(ordered, own), expected)


@given(
    st.lists(st.integers(0, 6).map(float), min_size=1, max_size=40),
    st.data(),
)
def test_median_of_others_is_the_median_without_the_episode(values, data):
    # ties included: leaving out any one of equal values gives the same median
    column = np.asarray(values)
    position = data.draw(st.integers(0, column.size - 1))
    stranger = data.draw(st.floats(-10, 20).filter(lambda v: v not in values))
    got = median_of_others(np.sort(column)[:, None], np.array([[column[position]], [stranger]]))
    others = np.delete(column, position) if column.size >= 2 else column
    assert got[0, 0] == np.median(others)
    assert got[1, 0] == np.median(column)
    # bounded influence: one episode moves it at most to a neighbouring rank
    ordered = np.sort(column)
    low, high = (
        ordered[max((column.size - 2) // 2, 0)],
        ordered[min(column.size // 2 + 1, column.size - 1)],
    )
    assert low <= got[0, 0] <= high
    # the block screen's bound is never above any episode's vouch
    least = least_median_of_others(np.sort(column)[:, None])[0]
    assert least <= got[0, 0] and least <= got[1, 0]
    assert least in {median_of_others(ordered[:, None], np.array([[v]]))[0, 0] for v in values}


def _sparse_ticks(rng, n_ones, n_twos, n_threes):
    """A whole-tick dim that holds still and moves by 1-3 ticks now and then, never next to
    another move and never next to an impulse row (so every move is a monotone step)."""
    sizes = np.array([1] * n_ones + [2] * n_twos + [3] * n_threes, dtype=np.float64)
    free = np.array(
        [r for r in range(2, N_STEPS - 1, 3) if all(abs(r - i) > 2 for i in IMPULSE_ROWS)]
    )
    rows = rng.choice(free, size=sizes.size, replace=False)
    steps = np.zeros(N_STEPS)
    steps[rows] = sizes * rng.choice([-1.0, 1.0], size=sizes.size)
    return 100.0 + np.cumsum(steps)


def _four_episodes(p95_three: int):
    """Episodes of one sparse dim whose 95th-percentile moving steps are 2, 2, 2 and then
    3 for the last ``p95_three`` of them (40 moving steps each: the 38th largest decides)."""
    rng = np.random.default_rng(7)
    episodes = []
    for e in range(4):
        counts = (30, 5, 5) if e >= 4 - p95_three else (30, 10, 0)
        episodes.append(_sparse_ticks(rng, *counts)[:, None])
    return episodes


def _with_impulses(episode):
    out = episode.copy()
    for row, sign in zip(IMPULSE_ROWS, (1.0, -1.0, 1.0), strict=True):
        out[row, 0] += sign * 6.0  # 3x the episode's largest step (2 ticks)
    return out


def test_an_episode_cannot_vouch_for_its_own_impulses_through_the_dataset():
    episodes = _four_episodes(p95_three=1)
    episodes[1] = _with_impulses(episodes[1])  # its own p95 step becomes the impulses' 6
    batch = batch_from_episodes(episodes)
    pooled = smoothness_scales(batch, scales=batch_scales(batch))
    np.testing.assert_allclose(pooled.episode_large_steps[:, 0], [2.0, 2.0, 3.0, 6.0], rtol=1e-12)
    # the plain median of the four (2.5) would vouch for 6 <= 2.5 x 2.5; the others' (2) not
    assert pooled.large_step[0] == pytest.approx(2.5, rel=1e-12)
    assert SPIKES["own_steps"] * 2.5 >= 6.0
    spikes = jerk_spikes(batch, pooled=pooled, **SPIKES)
    assert spikes.count.tolist() == [0, 3, 0, 0]
    assert spikes.spikes.start_step.tolist() == list(IMPULSE_ROWS)


def test_other_episodes_that_move_that_fast_still_vouch():
    # two of the three others really take 3-tick steps: their median (3) vouches for 6 < 7.5
    episodes = _four_episodes(p95_three=2)
    episodes[1] = _with_impulses(episodes[1])
    batch = batch_from_episodes(episodes)
    pooled = smoothness_scales(batch, scales=batch_scales(batch))
    np.testing.assert_allclose(pooled.episode_large_steps[:, 0], [2.0, 3.0, 3.0, 6.0], rtol=1e-12)
    assert jerk_spikes(batch, pooled=pooled, **SPIKES).count.tolist() == [0, 0, 0, 0]
