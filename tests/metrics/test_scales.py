"""Fast scale and segment kernels against their plain definitions (bit for bit)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from calibra_engine.audit.reference import measure_reference
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.metrics import _order_stats, _segments
from calibra_engine.metrics._segments import (
    column_reduce,
    dtype_limit,
    memo,
    rows_within,
    step_diff,
    step_speed,
    transposed,
)
from calibra_engine.metrics.scales import (
    NOISE_ULPS,
    REFERENCE_EPISODES,
    SHARED_STEP_QUANTILES,
    _column_scales,
    dataset_scales,
    episode_quantile,
    moving_step_key,
    moving_step_quantile,
    moving_steps,
    nan_median_rows,
    noise_floor,
    reference_episodes,
    sorted_percentiles,
)
from calibra_engine.metrics.smoothness import smoothness_scales


def _naive(values: np.ndarray, offsets: np.ndarray, q: float) -> np.ndarray:
    """Per episode and dim: the floor(q (c - 1))-th smallest finite value, exactly."""
    values = values.reshape(values.shape[0], -1).astype(np.float64)
    values = np.where(np.isfinite(values), values, np.nan)
    out = np.full((offsets.size - 1, values.shape[1]), np.nan)
    for e in range(offsets.size - 1):
        for j in range(values.shape[1]):
            finite = np.sort(values[offsets[e] : offsets[e + 1], j])
            finite = finite[np.isfinite(finite)]
            if finite.size:
                out[e, j] = finite[int(np.floor(q * (finite.size - 1)))]
    return out


@pytest.mark.parametrize("block_values", [_order_stats.BLOCK_VALUES, 37])  # 37: many cut blocks
@pytest.mark.parametrize("seed", range(40))
def test_episode_quantile_matches_a_per_episode_loop(
    seed: int, block_values: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(_order_stats, "BLOCK_VALUES", block_values)
    rng = np.random.default_rng(seed)
    n_episodes = int(rng.integers(1, 30))
    longest = 200 if seed % 4 == 3 else 40  # short rows are counted, long ones bisected
    if seed % 3:
        lengths = rng.integers(0 if seed % 5 == 0 else 1, longest, n_episodes)
    else:
        lengths = np.full(n_episodes, int(rng.integers(1, longest)))
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    values = rng.normal(size=(int(offsets[-1]), int(rng.integers(1, 5))))
    values *= 10 ** rng.uniform(-6, 6)
    if seed % 2:
        values = np.round(values, 1)  # ties
    if seed % 4 == 1:
        values[rng.random(values.shape) < 0.3] = np.nan
    if seed % 7 == 2:
        values[rng.random(values.shape) < 0.1] = np.inf
        values[rng.random(values.shape) < 0.1] = -np.inf
    if seed % 6 == 3:
        values[:, -1] = np.nan  # an all-NaN dim
    if seed % 8 == 5:
        values = values.astype(np.float32)
    quantiles = (0.0, 0.05, 0.5, 0.95, 1.0)
    got = episode_quantile(values, offsets, quantiles)
    for q, found in zip(quantiles, got, strict=True):
        np.testing.assert_array_equal(found, _naive(values, offsets, q))
    np.testing.assert_array_equal(episode_quantile(values, offsets, 0.5), got[2])
    noise = noise_floor(values) * 1e5  # some steps count as still
    with np.errstate(invalid="ignore"):
        moving = moving_steps(values, offsets, noise)
    for found, expected in zip(
        moving_step_quantile(values, offsets, noise, quantiles),
        episode_quantile(moving, offsets, quantiles),
        strict=True,
    ):
        np.testing.assert_array_equal(found, expected)


def test_episode_quantile_of_a_1d_column_is_n_by_1() -> None:
    offsets = np.array([0, 3, 5])
    out = episode_quantile(np.array([3.0, 1.0, 2.0, np.nan, 7.0]), offsets, 0.5)
    assert out.shape == (2, 1)
    np.testing.assert_allclose(out[:, 0], [2.0, 7.0], rtol=1e-12)


@pytest.mark.parametrize("shape", [(1, 3), (7, 1), (1000, 7), (1001, 7), (333, 100), (50, 2000)])
def test_column_reduce_equals_a_plain_reduce(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0])
    values = rng.normal(size=shape).astype(np.float32)
    values[rng.random(shape) < 0.1] = np.nan
    for ufunc in (np.fmax, np.fmin, np.maximum, np.minimum):
        np.testing.assert_array_equal(
            column_reduce(ufunc, values), ufunc.reduce(values, axis=0), strict=True
        )


def test_noise_floor_reads_only_finite_magnitudes() -> None:
    rng = np.random.default_rng(3)
    values = (rng.normal(size=(500, 4)) * [1.0, 1e3, 1e-3, 1.0]).astype(np.float32)
    values[::7, 0] = np.nan
    values[5, 1] = -np.inf
    values[:, 3] = np.nan  # nothing finite: a zero magnitude
    expected = np.where(np.isfinite(values), np.abs(values), 0.0).max(axis=0, initial=0.0)
    expected = NOISE_ULPS * np.spacing(expected.astype(np.float32)).astype(np.float64)
    np.testing.assert_array_equal(noise_floor(values), expected)
    np.testing.assert_array_equal(
        noise_floor(values[:, :3][np.isfinite(values[:, 1])]),
        noise_floor(np.nan_to_num(values[:, :3], posinf=0, neginf=0)),
    )


def test_step_speed_is_the_norm_of_scaled_steps_and_is_remembered() -> None:
    rng = np.random.default_rng(4)
    values = rng.normal(size=(60, 3)).astype(np.float32)
    values[10, 1] = np.inf
    offsets = np.array([0, 25, 60])
    step = np.array([0.5, 2.0, np.inf])
    clean = np.where(np.isfinite(values), values, np.nan).astype(np.float64)
    with np.errstate(invalid="ignore"):
        expected = np.sqrt(np.sum((step_diff(clean, offsets) / step) ** 2, axis=1))
    frozen = values.copy()
    frozen.flags.writeable = False
    first = step_speed(frozen, offsets, step)
    np.testing.assert_array_equal(first, expected)
    assert step_speed(frozen, offsets, step) is first  # remembered: read-only input
    assert step_speed(frozen, offsets, step * 2) is not first  # another key
    assert step_speed(values, offsets, step) is not step_speed(values, offsets, step)
    assert not first.flags.writeable


def test_memo_forgets_an_array_once_it_is_freed() -> None:
    values = np.zeros(10)
    values.flags.writeable = False
    memo(values, "probe", lambda: 1)
    slot = (id(values), "probe")
    assert slot in _segments._MEMO
    del values
    assert slot not in _segments._MEMO


@pytest.mark.parametrize("n_values", [1, 2, 3, 4, 5, 7, 8, 9, 100, 101, 102, 103, 250_001])
def test_sorted_percentiles_equal_numpy_percentile(n_values: int) -> None:
    rng = np.random.default_rng(n_values)
    rows = np.sort(rng.normal(size=(3, n_values)) * 10 ** rng.uniform(-6, 6), axis=1)
    for rows_of in (rows, rows.astype(np.float32)):
        expected = np.percentile(rows_of.astype(np.float64), [25, 50, 75], axis=1)
        for found, want in zip(
            sorted_percentiles(rows_of, (25.0, 50.0, 75.0)), expected, strict=True
        ):
            np.testing.assert_array_equal(found, want)


def test_dtype_limit_compares_float32_exactly_like_float64() -> None:
    rng = np.random.default_rng(5)
    values = (rng.normal(size=20_000) * 10 ** rng.uniform(-30, 30, 20_000)).astype(np.float32)
    values[:5] = [np.nan, np.inf, -np.inf, 0.0, np.finfo(np.float32).max]
    limits = np.concatenate(
        [
            *(values[5:100].astype(np.float64) * factor for factor in (1 - 1e-12, 1, 1 + 1e-12)),
            [0.0, 1e300, np.inf, 3.4e38, 1e-50],
        ]
    )
    for limit in limits:
        fast = values <= dtype_limit(np.array([limit]), values.dtype)[0]
        np.testing.assert_array_equal(fast, values.astype(np.float64) <= limit)


def _many_episodes(n_episodes: int, seed: int = 0) -> EpisodeBatch:
    rng = np.random.default_rng(seed)
    lengths = rng.integers(8, 14, n_episodes)
    offsets = offsets_from_lengths(lengths)
    action = np.cumsum(rng.normal(size=(int(offsets[-1]), 3)), axis=0).astype(np.float32)
    action[:, 2] = 1.0
    moving = int(offsets[1001])  # dim 2 moves only in episode 1001, never in the sample
    action[moving + 3 : moving + 6, 2] = [2.0, 3.0, 2.5]
    return EpisodeBatch(
        action=action,
        state=None,
        timestamp_s=np.zeros(int(offsets[-1])),
        offsets=offsets,
        episode_index=np.arange(n_episodes),
        fps_hz=10.0,
    )


def test_median_scales_read_the_reference_episodes_above_2000() -> None:
    assert reference_episodes(REFERENCE_EPISODES) is None
    batch = _many_episodes(2_999)
    picks = reference_episodes(batch.n_episodes)
    assert picks.size == REFERENCE_EPISODES and 1001 not in picks
    assert picks[0] == 0 and picks[-1] == batch.n_episodes - 1
    ref = measure_reference(batch)
    noise = noise_floor(batch.action)  # every step, not the sample's
    np.testing.assert_array_equal(ref.scales.action_noise, noise)
    sample = batch.select(picks)
    with np.errstate(invalid="ignore"):
        moving = moving_steps(sample.action, sample.offsets, noise)
    low, median = episode_quantile(moving, sample.offsets, (0.05, 0.5))
    resolution, step = nan_median_rows(low), nan_median_rows(median)
    np.testing.assert_array_equal(ref.scales.action_resolution[:2], resolution[:2])
    np.testing.assert_array_equal(ref.scales.action_step[:2], np.fmax(step, resolution)[:2])
    # dim 2 is static in the sample but moves in episode 1001: not static, scales from all
    assert not ref.scales.action_static.any()
    everything = _column_scales(batch.action, batch.offsets, None)
    np.testing.assert_array_equal(ref.scales.action_step[2], everything["step"][2])
    pooled = smoothness_scales(sample, scales=ref.scales)
    np.testing.assert_array_equal(ref.smoothness.jerk, pooled.jerk)
    assert ref.smoothness.speed == pooled.speed
    # the fences and dead-dimension tables read every episode
    assert ref.n_episodes == batch.n_episodes
    assert ref.episode_ranges.shape == (batch.n_episodes, 3)


@pytest.mark.parametrize("n_dims", [1, 2, 7, 8, 9, 16, 17, 100, 128, 129, 300])
def test_step_speed_sums_in_numpys_order(n_dims: int) -> None:
    rng = np.random.default_rng(n_dims)
    values = (rng.normal(size=(400, n_dims)) * 10 ** rng.uniform(-3, 3, n_dims)).astype(np.float32)
    values[rng.random(values.shape) < 0.01] = np.nan
    offsets = np.array([0, 7, 150, 400])
    step = rng.uniform(0.1, 2.0, n_dims)
    step[::5] = np.inf
    with np.errstate(invalid="ignore"):
        expected = np.sqrt(np.sum((step_diff(values, offsets) / step) ** 2, axis=1))
    np.testing.assert_array_equal(step_speed(values, offsets, step), expected)


@pytest.mark.parametrize("n_dims", [3, 40])
def test_segment_extent_is_the_per_episode_max_min_and_count(n_dims: int) -> None:
    rng = np.random.default_rng(n_dims)
    lengths = rng.integers(1, 60, 30)
    offsets = offsets_from_lengths(lengths)
    values = rng.normal(size=(int(offsets[-1]), n_dims)).astype(np.float32)
    for finite in (True, False):
        if not finite:
            values[rng.random(values.shape) < 0.2] = np.nan
        high, low, count = _order_stats._extent(values, offsets)
        for e in range(lengths.size):
            rows = values[offsets[e] : offsets[e + 1]].astype(np.float64)
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                np.testing.assert_array_equal(high[e], np.nanmax(rows, axis=0))
                np.testing.assert_array_equal(low[e], np.nanmin(rows, axis=0))
            np.testing.assert_array_equal(count[e], np.isfinite(rows).sum(axis=0))


@pytest.mark.parametrize("shape", [(0, 3), (1, 1), (70_000, 1), (1000, 7), (5000, 100)])
def test_transposed_is_a_contiguous_transpose(shape: tuple[int, int]) -> None:
    values = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    out = transposed(values[::1])
    assert out.flags.c_contiguous and out.dtype == values.dtype
    np.testing.assert_array_equal(out, values.T)
    np.testing.assert_array_equal(transposed(values[::3]), values[::3].T)


@pytest.mark.parametrize("seed", range(12))
def test_rows_within_equals_the_row_reduction(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_dims = int(rng.integers(1, 12))
    values = rng.normal(size=(300, n_dims)).astype(np.float32 if seed % 2 else np.float64)
    values[rng.random(300) < 0.3] = 0.0  # whole zero rows
    values[rng.random(values.shape) < 0.05] = np.nan
    values[100:140] = values[99]  # repeats
    limit = np.full(n_dims, 1e-3)
    limit[::3] = np.inf if seed % 3 else 1e-3
    with np.errstate(invalid="ignore"):
        within = (np.abs(values) <= limit).all(axis=1)
        repeats = np.zeros(300, bool)
        repeats[1:] = (np.abs(np.diff(values, axis=0)).astype(np.float64) <= limit).all(axis=1)
    np.testing.assert_array_equal(rows_within(values, limit), within)
    np.testing.assert_array_equal(rows_within(values, limit, steps=True), repeats)


def test_dataset_scales_remember_every_episodes_moving_step_quantiles() -> None:
    batch = _many_episodes(1_200, seed=3)  # <= 2,000 episodes: every one measured
    scales = dataset_scales(batch)
    noise = scales.action_noise
    with np.errstate(invalid="ignore"):
        moving = moving_steps(batch.action, batch.offsets, noise)
    for quantile in SHARED_STEP_QUANTILES:
        key = moving_step_key(batch.offsets, noise, quantile)
        table = memo(batch.action, key, lambda: None)  # remembered: never recomputed here
        assert table is not None and not table.flags.writeable
        np.testing.assert_array_equal(table, episode_quantile(moving, batch.offsets, quantile))
