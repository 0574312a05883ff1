"""The blocked smoothness kernels (#13) give bit-identical values to the whole-column ones.

``smoothness_before_13`` is the module as it was before the speed work; every public kernel
must return the same arrays (NaN where it had NaN) on random batches with short episodes,
NaN/inf values, quantized and static dims, more than 8 dims (numpy's pairwise row sums),
tiny blocks (many blocks, padded layouts), on the demo and on the shared datasets.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.formats import load_dataset
from calibra_engine.metrics import _blocks, _columns, _segments
from calibra_engine.metrics import smoothness as new
from calibra_engine.metrics._segments import step_diff
from calibra_engine.metrics.scales import dataset_scales, episode_quantile, moving_steps
from calibra_engine.metrics.smoothness.scales import OWN_STEP_QUANTILE
from calibra_engine.package_data import demo_dir
from tests.conftest import shared_dataset
from tests.metrics import smoothness_before_13 as old

SPIKE_MAGNITUDE, OWN_STEPS, JUMP_SPEED = 30.0, 2.5, 6.0
HDF5 = "robosuite_v1.0.1/robosuite/models/assets/demonstrations"


def _same(a: np.ndarray, b: np.ndarray, what: str) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), what


def _same_ranges(a, b, what: str) -> None:
    for field in ("episode_position", "start_step", "stop_step"):
        _same(getattr(a, field), getattr(b, field), f"{what}.{field}")


def _copy(batch: EpisodeBatch) -> EpisodeBatch:
    """The same data as a new object: nothing measured on ``batch`` is shared with it."""
    return batch.select(np.arange(batch.n_episodes))


def _kernels(module, batch: EpisodeBatch, scales, pooled, column: str) -> dict:
    spikes = module.jerk_spikes(
        batch,
        column=column,
        scales=scales,
        pooled=pooled,
        spike_magnitude=SPIKE_MAGNITUDE,
        own_steps=OWN_STEPS,
    )
    jumps = module.velocity_discontinuities(
        batch, column=column, scales=scales, pooled=pooled, jump_speed=JUMP_SPEED
    )
    return {
        "spikes": spikes,
        "jumps": jumps,
        "ldlj_windowed": module.ldlj_windowed(batch, column=column, scales=scales),
        "ldlj": module.ldlj(batch, column=column, scales=scales),
    }


def _check(out_old: dict, out_new: dict) -> None:
    s0, s1 = out_old["spikes"], out_new["spikes"]
    for field in ("rate", "count", "spike_rows", "jerk_magnitude"):
        _same(getattr(s0, field), getattr(s1, field), f"jerk_spikes.{field}")
    _same_ranges(s0.spikes, s1.spikes, "jerk_spikes.spikes")
    v0, v1 = out_old["jumps"], out_new["jumps"]
    for field in ("rate", "count", "velocity_jump"):
        _same(getattr(v0, field), getattr(v1, field), f"velocity_discontinuities.{field}")
    _same_ranges(v0.ranges, v1.ranges, "velocity_discontinuities.ranges")
    _same(out_old["ldlj_windowed"], out_new["ldlj_windowed"], "ldlj_windowed")
    _same(out_old["ldlj"], out_new["ldlj"], "ldlj")


def _not_computed(*_: object) -> None:
    raise AssertionError("step_speed recomputed: smoothness_scales did not share its speeds")


def assert_same_as_before(batch: EpisodeBatch, column: str = "action") -> None:
    """Every public smoothness kernel equals the pre-#13 one on ``batch``, bit for bit."""
    scales = dataset_scales(batch)
    pooled_old = old.smoothness_scales(batch, column=column, scales=scales)
    expected = _kernels(old, batch, scales, pooled_old, column)
    # kernels first on a fresh object (nothing shared), then after smoothness_scales (shared)
    fresh = _copy(batch)
    _check(expected, _kernels(new, fresh, scales, pooled_old, column))
    # on ``batch`` the moving-step quantiles dataset_scales remembered are read; on a fresh
    # copy nothing is remembered and smoothness_scales sorts the steps itself
    pooled_fresh = new.smoothness_scales(_copy(batch), column=column, scales=scales)
    pooled_new = new.smoothness_scales(batch, column=column, scales=scales)
    for field in ("step", "jerk", "resolution", "noise", "large_step", "velocity_step"):
        _same(getattr(pooled_old, field), getattr(pooled_new, field), f"pooled.{field}")
        _same(getattr(pooled_old, field), getattr(pooled_fresh, field), f"fresh pooled.{field}")
    assert pooled_old.speed == pooled_new.speed == pooled_fresh.speed
    # the blocks' speeds are what step_speed computes, and it now reads them without computing
    stored = getattr(batch, column)
    compute, _segments._step_speed = _segments._step_speed, _not_computed
    try:
        shared = _segments.step_speed(stored, batch.offsets, pooled_new.step)
    finally:
        _segments._step_speed = compute
    _same(compute(stored, batch.offsets, pooled_new.step), shared, "step_speed")
    _check(expected, _kernels(new, batch, scales, pooled_new, column))
    # jerk_spikes remembered each episode's p95 moving step, as the scales' quantile would be
    key = _columns.moving_step_key(batch.offsets, pooled_new.noise, OWN_STEP_QUANTILE)
    remembered = _segments.memo(stored, key, _not_computed)
    cleaned = np.where(np.isfinite(stored), stored, np.nan)
    moving = moving_steps(cleaned, batch.offsets, pooled_new.noise)
    expected_step = episode_quantile(moving, batch.offsets, OWN_STEP_QUANTILE)
    _same(expected_step, remembered, "p95 moving step")
    values = np.asarray(batch.action, np.float64)
    values[~np.isfinite(values)] = np.nan  # as the kernels pass it
    _same(
        old.impulse_heights(values, batch.offsets),
        new.impulse_heights(values, batch.offsets),
        "impulse_heights",
    )


@st.composite
def awkward_batches(draw: st.DrawFn) -> EpisodeBatch:
    """Short and long episodes, NaN/inf, quantized, static and repeated dims, 1-12 dims."""
    n_episodes = draw(st.integers(1, 12))
    lengths = np.array(draw(st.lists(st.integers(1, 80), min_size=n_episodes, max_size=n_episodes)))
    n_dims = draw(st.sampled_from([1, 2, 3, 7, 8, 9, 12]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n_steps = int(lengths.sum())
    action = np.cumsum(rng.normal(0, 0.05, (n_steps, n_dims)), axis=0)
    action += 0.5 * np.sin(np.arange(n_steps)[:, None] / rng.uniform(3, 30, n_dims))
    if draw(st.booleans()):  # quantized dims (servo ticks)
        action[:, ::2] = np.round(action[:, ::2] * 20) / 20
    if draw(st.booleans()):  # a static dim and a dim that is mostly held
        action[:, 0] = 1.25
        if n_dims > 1:
            action[:, -1] = np.repeat(rng.integers(0, 3, n_steps // 5 + 1), 5)[:n_steps]
    if draw(st.booleans()):  # spikes
        rows = rng.integers(0, n_steps, max(n_steps // 50, 1))
        action[rows, rng.integers(0, n_dims, rows.size)] += rng.normal(0, 5, rows.size)
    if draw(st.booleans()):  # missing values
        action[rng.random(action.shape) < 0.03] = np.nan
        action[rng.random(action.shape) < 0.01] = np.inf
    timestamp_s = np.concatenate([np.arange(n) / 30.0 for n in lengths])
    if draw(st.booleans()):  # jittery, sometimes repeated stamps
        timestamp_s = timestamp_s + rng.choice([0.0, 0.0, 0.01, -0.04], n_steps)
    return EpisodeBatch(
        action=action.astype(np.float32),
        state=None,
        timestamp_s=timestamp_s,
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )


@contextmanager
def _block_elements(n_values: int) -> Iterator[None]:
    saved, _blocks.BLOCK_ELEMENTS = _blocks.BLOCK_ELEMENTS, n_values
    try:
        yield
    finally:
        _blocks.BLOCK_ELEMENTS = saved


@settings(max_examples=60)
@given(batch=awkward_batches(), block_elements=st.sampled_from([8, 64, 1 << 16]))
def test_blocked_kernels_match_the_whole_column_ones(batch, block_elements):
    with _block_elements(block_elements):
        assert_same_as_before(batch)


def test_demo_matches_before():
    assert_same_as_before(load_dataset(demo_dir()))


@pytest.mark.real_data
@pytest.mark.parametrize(
    "name",
    [
        "g1_inspire_lerobot",
        "piper_act_pickplace/dataset",
        "so101_bimanual_cloth/dataset",
        "so101_record_test",
        "franka_teach_mcap",
        f"{HDF5}/door/panda/demo.hdf5",
        f"{HDF5}/lift/panda/demo.hdf5",
    ],
)
def test_shared_datasets_match_before(name):
    batch = load_dataset(shared_dataset(name))
    # the kernels score positions: robosuite's delta commands as the trajectory they command
    # (the old module judged a delta command by its own second difference instead)
    assert_same_as_before(new.commanded_motion(batch))
    if batch.state is not None:
        assert_same_as_before(batch, column="state")


@settings(max_examples=30)
@given(
    n_episodes=st.integers(1, 12),
    length=st.integers(1, 60),
    n_dims=st.sampled_from([1, 3, 7, 9]),
    seed=st.integers(0, 2**32 - 1),
    block_elements=st.sampled_from([8, 64, 1 << 16]),
)
def test_equal_lengths_finite_float32_match_before(
    n_episodes, length, n_dims, seed, block_elements
):
    """Known equal counts per row: the own median |Δ³| is one partition, not a sort."""
    rng = np.random.default_rng(seed)
    n_steps = n_episodes * length
    action = np.cumsum(rng.normal(0, 0.05, (n_steps, n_dims)), axis=0)
    rows = rng.integers(0, n_steps, max(n_steps // 40, 1))
    action[rows, rng.integers(0, n_dims, rows.size)] += rng.normal(0, 5, rows.size)
    if rng.random() < 0.5:  # quantized: ties
        action = np.round(action * 20) / 20
    batch = EpisodeBatch(
        action=action.astype(np.float32),
        state=None,
        timestamp_s=np.tile(np.arange(length) / 30.0, n_episodes),
        offsets=offsets_from_lengths(np.full(n_episodes, length)),
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )
    with _block_elements(block_elements):
        assert_same_as_before(batch)


@settings(max_examples=30)
@given(
    n_episodes=st.integers(1, 10),
    length=st.integers(4, 40),
    n_dims=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
    block_elements=st.sampled_from([4, 50, 1 << 16]),
)
def test_known_equal_counts_partition_equal_episode_quantile(
    n_episodes, length, n_dims, seed, block_elements
):
    rng = np.random.default_rng(seed)
    offsets = offsets_from_lengths(np.full(n_episodes, length))
    values = np.round(rng.normal(size=(int(offsets[-1]), n_dims)), 1)  # ties
    values[offsets[:-1, None] + np.arange(3)] = np.nan  # as |Δ³|: NaN on the first 3 steps
    for q in (0.5, 0.9):
        stats = _blocks.OrderStats.empty(n_episodes, n_dims, (q,))
        with _block_elements(block_elements):
            for block in _blocks.episode_blocks(offsets, n_dims):
                known = np.full((n_dims, block.lengths.size), length - 3)
                rows = np.ascontiguousarray(values[block.rows].T)
                _blocks.block_order_stats(rows, block, stats, known)
        (expected,) = episode_quantile(values, offsets, (q,))
        _same(expected, _blocks.finish_quantile(stats, q), f"quantile {q}")


@settings(max_examples=40)
@given(
    lengths=st.lists(st.integers(1, 40), min_size=1, max_size=10),
    n_dims=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
    block_elements=st.sampled_from([4, 50, 1 << 16]),
)
def test_block_order_stats_equal_episode_quantile(lengths, n_dims, seed, block_elements):
    rng = np.random.default_rng(seed)
    offsets = offsets_from_lengths(lengths)
    values = np.round(rng.normal(size=(int(offsets[-1]), n_dims)), 1)  # ties
    values[rng.random(values.shape) < 0.2] = np.nan
    quantiles = (0.05, 0.5, 0.9, 0.95)
    stats = _blocks.OrderStats.empty(len(lengths), n_dims, quantiles)
    with _block_elements(block_elements):
        for block in _blocks.episode_blocks(offsets, n_dims):
            _blocks.block_order_stats(np.ascontiguousarray(values[block.rows].T), block, stats)
    for q, expected in zip(quantiles, episode_quantile(values, offsets, quantiles), strict=True):
        _same(expected, _blocks.finish_quantile(stats, q), f"quantile {q}")


@settings(max_examples=40)
@given(
    lengths=st.lists(st.integers(1, 40), min_size=1, max_size=10),
    n_dims=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
    block_elements=st.sampled_from([4, 50, 1 << 16]),
)
def test_pair_order_stats_equal_block_order_stats_at_its_pairs(
    lengths, n_dims, seed, block_elements
):
    rng = np.random.default_rng(seed)
    offsets = offsets_from_lengths(lengths)
    values = np.round(rng.normal(size=(int(offsets[-1]), n_dims)), 1)  # ties
    values[rng.random(values.shape) < 0.2] = np.nan
    values[rng.random(values.shape) < 0.05] = np.inf
    quantiles = (0.5, 0.95)
    every = _blocks.OrderStats.empty(len(lengths), n_dims, quantiles)
    picked = _blocks.OrderStats.empty(len(lengths), n_dims, quantiles)
    read = np.zeros((len(lengths), n_dims), dtype=bool)
    with _block_elements(block_elements):
        for block in _blocks.episode_blocks(offsets, n_dims):
            rows = np.ascontiguousarray(values[block.rows].T)
            _blocks.block_order_stats(rows, block, every)
            n_pairs = int(rng.integers(1, 2 * block.lengths.size * n_dims + 1))
            episodes = rng.integers(0, block.lengths.size, n_pairs)  # repeats allowed
            dims = rng.integers(0, n_dims, n_pairs)
            _blocks.pair_order_stats(rows, block, episodes, dims, picked)
            read[block.episodes.start + episodes, dims] = True
    _same(every.counts[read], picked.counts[read], "counts")
    for q in quantiles:
        full, pairs = _blocks.finish_quantile(every, q), _blocks.finish_quantile(picked, q)
        _same(full[read], pairs[read], f"quantile {q}")


def test_blocks_cover_every_episode_once_and_bound_padding():
    lengths = np.array([5, 400, 3, 3, 3, 200, 200, 1, 60_000, 7])
    offsets = offsets_from_lengths(lengths)
    blocks = _blocks.episode_blocks(offsets, 7)
    covered = np.concatenate([np.arange(b.episodes.start, b.episodes.stop) for b in blocks])
    np.testing.assert_array_equal(covered, np.arange(lengths.size))
    for block in blocks:
        assert block.rows == slice(
            int(offsets[block.episodes.start]), int(offsets[block.episodes.stop])
        )
        padded = block.width * block.lengths.size
        assert block.lengths.size == 1 or padded <= _blocks.MAX_PAD_RATIO * block.lengths.sum()


@pytest.mark.parametrize("n_dims", [1, 2, 7, 8, 9, 15, 16, 17, 100, 127, 128, 129, 300])
def test_row_sums_equal_numpy(n_dims):
    rng = np.random.default_rng(n_dims)
    values = rng.normal(size=(1000, n_dims)) * 10.0 ** rng.integers(-8, 8, (1000, n_dims))
    values[rng.random(values.shape) < 0.05] = np.nan
    rows = np.ascontiguousarray(values.T)
    _same(np.sum(values**2, axis=1), _blocks.sum_of_squares(rows), "sum of squares")
    offsets = offsets_from_lengths([400, 1, 599])
    _same(step_diff(values, offsets).T, _blocks.step_diff_rows(rows, offsets), "step_diff")
