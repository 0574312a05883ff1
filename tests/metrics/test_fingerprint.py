"""Trajectory fingerprints, content hashes and fingerprint-space neighbour search."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics.fingerprint import fingerprint_neighbors, trajectory_fingerprint
from calibra_engine.metrics.scales import DatasetScales, dataset_scales
from calibra_engine.metrics.twins import content_hash, exact_twins
from tests.strategies import batch_from_episodes, episode_batches


def _unit_scales(n_dims: int, action_range: float = 1.0) -> DatasetScales:
    return DatasetScales(1 / 30, np.ones(n_dims), np.full(n_dims, action_range))


def test_ramp_golden():
    # a_t = t for t = 0..4; 3 points sample t = 0, 2, 4; median 2, range 2 -> [-1, 0, 1].
    batch = batch_from_episodes([np.arange(5.0)])
    fingerprint = trajectory_fingerprint(batch, n_points=3, scales=_unit_scales(1, 2.0))
    np.testing.assert_allclose(fingerprint, [[-1.0, 0.0, 1.0]])


def test_linear_interpolation_between_steps():
    # Two steps [0, 10] and [0, 10] again: 5 points at positions 0, .25, .5, .75, 1;
    # the dataset median is 5 and the range 1, so values are 0, 2.5, ..., 10 minus 5.
    batch = batch_from_episodes([np.array([0.0, 10.0]), np.array([0.0, 10.0])])
    fingerprint = trajectory_fingerprint(batch, n_points=5, scales=_unit_scales(1))
    np.testing.assert_allclose(fingerprint[0], [-5.0, -2.5, 0.0, 2.5, 5.0])


def test_one_step_episode_repeats_its_step_and_layout_is_sample_major():
    batch = batch_from_episodes([np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]])])
    fingerprint = trajectory_fingerprint(batch, n_points=2, scales=_unit_scales(2))
    # medians (2, 3): episode 0 -> [(-1, -1), (-1, -1)] flattened sample by sample
    np.testing.assert_allclose(fingerprint, [[-1, -1, -1, -1], [1, 1, 1, 1]])


def _reference_fingerprint(batch, n_points, scales):
    action = batch.action.astype(np.float64)
    median = np.median(action, axis=0)
    rows = []
    for position in range(batch.n_episodes):
        episode = action[batch.episode_rows(position)]
        grid = np.linspace(0, len(episode) - 1, n_points)
        steps = np.arange(len(episode))
        columns = [np.interp(grid, steps, episode[:, d]) for d in range(episode.shape[1])]
        rows.append(((np.stack(columns, axis=1) - median) / scales.action_range).ravel())
    return np.array(rows)


@given(episode_batches(max_episodes=6, max_length=40), st.integers(2, 12))
def test_matches_reference_loop(batch, n_points):
    scales = dataset_scales(batch)
    np.testing.assert_allclose(
        trajectory_fingerprint(batch, n_points=n_points, scales=scales),
        _reference_fingerprint(batch, n_points, scales),
        rtol=1e-6,
        atol=1e-5,  # the kernel takes the dataset median in float32 (one rounding)
    )


@given(episode_batches(min_episodes=2, max_episodes=6), st.randoms(use_true_random=False))
def test_permuting_episodes_permutes_rows(batch, random):
    order = list(range(batch.n_episodes))
    random.shuffle(order)
    scales = dataset_scales(batch)
    np.testing.assert_allclose(
        trajectory_fingerprint(batch.select(order), scales=scales),
        trajectory_fingerprint(batch, scales=scales)[order],
        rtol=1e-6,
        atol=1e-9,
    )


def test_non_finite_marks_only_that_row_nan_without_warning():
    episodes = [np.linspace(0, 1, 10), np.linspace(0, 2, 10), np.linspace(0, 3, 10)]
    episodes[1] = episodes[1].copy()
    episodes[1][9] = np.inf  # the last step is always sampled
    batch = batch_from_episodes(episodes)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fingerprint = trajectory_fingerprint(batch, n_points=4)
    assert np.isnan(fingerprint[1]).all()
    assert np.isfinite(fingerprint[[0, 2]]).all()


def test_bad_options():
    batch = batch_from_episodes([np.arange(4.0)])
    with pytest.raises(OptionError, match="n_points must be at least 2; found 1"):
        trajectory_fingerprint(batch, n_points=1)
    with pytest.raises(SchemaError, match="expected a 'state' column"):
        trajectory_fingerprint(batch, column="state")


def test_content_hash_identifies_exact_copies_only():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(20, 3))
    one_bit = base.astype(np.float32).copy()
    one_bit.view(np.uint32)[7, 1] ^= 1  # flip the lowest mantissa bit
    swapped = base[[1, 0, *range(2, 20)]]
    negative_zero = np.zeros((4, 3))
    negative_zero[2, 1] = -0.0
    batch = batch_from_episodes(
        [base, one_bit, swapped, base, np.zeros((4, 3)), negative_zero, np.zeros((5, 3))]
    )
    hashes = content_hash(batch)
    assert hashes.dtype == np.uint64
    assert hashes[0] == hashes[3]  # same content at another position
    assert hashes[4] == hashes[5]  # -0.0 counts as 0.0
    assert len({int(h) for h in hashes[[0, 1, 2, 4, 6]]}) == 5  # bit, order, length matter


def test_exact_twins_verify_hash_collisions(monkeypatch):
    import calibra_engine.metrics.twins as twins_module

    base = np.arange(12.0).reshape(4, 3)
    batch = batch_from_episodes([base, base + 1, base, base + 1, base * 2])
    np.testing.assert_array_equal(exact_twins(batch), [-1, -1, 0, 1, -1])
    # Force every hash to collide: only the element-wise check can tell them apart.
    monkeypatch.setattr(
        twins_module, "content_hash", lambda b, column: np.zeros(b.n_episodes, np.uint64)
    )
    np.testing.assert_array_equal(exact_twins(batch), [-1, -1, 0, -1, -1])


def _brute_nearest(points):
    gaps = np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(axis=2))
    np.fill_diagonal(gaps, np.inf)
    return gaps


def test_nearest_is_exact_when_every_row_is_a_candidate():
    points = np.random.default_rng(1).normal(size=(40, 12))
    found = fingerprint_neighbors(points, n_candidates=39, eps=0.0)
    distance, position = found.nearest_distance, found.nearest_position
    gaps = _brute_nearest(points)
    np.testing.assert_allclose(distance, gaps.min(axis=1))
    np.testing.assert_array_equal(position, gaps.argmin(axis=1))


def test_nearest_never_undershoots_and_reports_real_rows():
    points = np.random.default_rng(2).normal(size=(300, 40))
    found = fingerprint_neighbors(points)
    distance, position = found.nearest_distance, found.nearest_position
    gaps = _brute_nearest(points)
    assert (distance >= gaps.min(axis=1) - 1e-9).all()
    np.testing.assert_allclose(distance, gaps[np.arange(300), position])
    assert (position != np.arange(300)).all()


def test_nearest_skips_non_finite_rows_and_handles_ties():
    points = np.array([[0.0, 0.0], [0.0, 0.0], [np.nan, 1.0], [3.0, 4.0]])
    found = fingerprint_neighbors(points, radius=1.0)
    distance, position = found.nearest_distance, found.nearest_position
    np.testing.assert_array_equal(distance, [0.0, 0.0, np.nan, 5.0])
    np.testing.assert_array_equal(position[:3], [1, 0, -1])
    assert position[3] in (0, 1)  # both twins lie at distance 5
    np.testing.assert_array_equal(found.within_position[:, 0], [1, 0, -1, -1])
    assert found.within_position.shape == (4, 8)
    assert fingerprint_neighbors(points).within_position.shape == (4, 0)


def test_radius_search_finds_every_pair_in_radius():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 30))
    points[150:] = points[:50] + rng.normal(scale=0.01, size=(50, 30))  # 50 close twins
    found = fingerprint_neighbors(points, radius=0.5, max_neighbors=4)
    distance, position = found.within_distance, found.within_position
    gaps = _brute_nearest(points)
    expected = [set(np.flatnonzero(row <= 0.5)) for row in gaps]
    found = [set(row[row >= 0].tolist()) for row in position]
    assert found == expected
    assert sum(len(s) for s in found) == 100  # each twin pair counted from both sides
    assert np.nanmax(distance) <= 0.5


def test_exact_twins_from_fingerprints_regroup_equal_samples_by_content():
    # Episodes 1 and 3 differ only at step 1, which no 2-point fingerprint samples: their
    # fingerprints (and row hashes) are equal, so the content hash must settle that group.
    base = np.arange(12.0).reshape(4, 3)
    between = base.copy()
    between[1] += 5.0
    signed = base.copy()
    signed[0, 0] = -0.0  # -0.0 counts as 0.0
    batch = batch_from_episodes([base, between, base * 2, base, between, signed])
    fingerprints = trajectory_fingerprint(batch, n_points=2, scales=_unit_scales(3))
    assert np.array_equal(fingerprints[0], fingerprints[1])
    expected = [-1, -1, -1, 0, 1, 0]
    np.testing.assert_array_equal(exact_twins(batch), expected)
    np.testing.assert_array_equal(exact_twins(batch, fingerprints=fingerprints), expected)


@given(
    episode_batches(max_episodes=10, max_length=6, non_finite=True),
    st.randoms(use_true_random=False),
)
def test_exact_twins_from_fingerprints_match_the_content_hash(batch, random):
    copies = [random.randrange(batch.n_episodes) for _ in range(4)]
    batch = batch.select(np.r_[np.arange(batch.n_episodes), copies])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        fingerprints = trajectory_fingerprint(batch, n_points=3)
    np.testing.assert_array_equal(exact_twins(batch, fingerprints=fingerprints), exact_twins(batch))


@given(
    st.integers(2, 60),
    st.integers(1, 40),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 0.5, 3.0]),
)
def test_exact_search_matches_brute_force(n_rows, n_features, seed, radius):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n_rows, n_features))
    copies = rng.integers(0, n_rows, size=n_rows // 3)
    points[: copies.size] = points[copies] + rng.normal(scale=0.05, size=(copies.size, 1))
    points[n_rows // 2] = points[0]  # an exact twin: a distance-0 tie
    found = fingerprint_neighbors(points, radius=radius, max_neighbors=3)
    gaps = _brute_nearest(points)
    np.testing.assert_allclose(found.nearest_distance, gaps.min(axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        gaps[np.arange(n_rows), found.nearest_position], found.nearest_distance, atol=1e-12
    )
    for row in range(n_rows):
        distance, position = found.within_distance[row], found.within_position[row]
        inside = np.flatnonzero(gaps[row] <= radius) if radius > 0 else np.array([], int)
        taken = position[position >= 0]
        assert taken.size == min(3, inside.size)
        assert set(taken) <= set(inside)
        np.testing.assert_allclose(distance[: taken.size], np.sort(gaps[row, inside])[: taken.size])


def test_exact_search_projects_many_rows_and_the_tree_agrees_within_the_radius(monkeypatch):
    import calibra_engine.metrics.fingerprint as fingerprint_module

    rng = np.random.default_rng(4)
    points = np.cumsum(rng.normal(size=(900, 64)), axis=1)  # > 512 rows: the projection
    points[600:] = points[:300] + rng.normal(scale=0.3, size=(300, 64))
    exact = fingerprint_neighbors(points, radius=3.0, max_neighbors=2)
    gaps = _brute_nearest(points)
    np.testing.assert_allclose(exact.nearest_distance, gaps.min(axis=1), rtol=1e-12)
    monkeypatch.setattr(fingerprint_module, "EXACT_MAX_ROWS", 0)  # force the k-d tree
    tree = fingerprint_neighbors(points, radius=3.0, max_neighbors=2)
    assert (tree.nearest_distance >= exact.nearest_distance - 1e-12).all()
    assert (np.isfinite(tree.within_distance) == np.isfinite(exact.within_distance)).all()


@given(
    st.integers(2, 300),
    st.integers(1, 40),
    st.integers(0, 2**32 - 1),
    st.sampled_from([2, 4096]),
    st.sampled_from([3, 128]),
)
def test_tree_nearest_is_the_first_best_of_its_ranked_candidates(
    n_rows, n_features, seed, split, chunk
):
    from unittest import mock

    from calibra_engine.metrics import tree_search
    from calibra_engine.metrics.tree_search import _nearest, _query, _space

    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n_rows, n_features)).cumsum(axis=1)
    points[n_rows // 2 :] = points[: n_rows - n_rows // 2] * (1 + 1e-3)  # many close ties
    space = _space(points, 8)
    distance, position = _query(space, n_rows, n_neighbors=8, eps=1.0)
    with (
        mock.patch.object(tree_search, "_SPLIT_ROWS", split),  # 2: re-ranked in two halves
        mock.patch.object(tree_search, "_RERANK_ROWS", chunk),  # 3: many chunk edges
    ):
        nearest_distance, nearest_position = _nearest(space, n_rows, n_candidates=8, eps=1.0)
    np.testing.assert_array_equal(nearest_distance, distance[:, 0])
    np.testing.assert_array_equal(nearest_position, position[:, 0])


def test_a_cloud_of_near_identical_rows_falls_back_to_the_tree():
    from calibra_engine.metrics.exact_neighbors import exact_neighbors

    rng = np.random.default_rng(5)
    points = rng.normal(scale=1e-3, size=(1200, 64))  # isotropic: no projection bound helps
    assert exact_neighbors(points, radius=1.0, n_within=8) is None
    found = fingerprint_neighbors(points, radius=1.0)  # the k-d tree answers instead
    assert (found.within_position >= 0).all()
    gaps = _brute_nearest(points)
    assert (found.nearest_distance >= gaps.min(axis=1) - 1e-12).all()


def _hash_one_pass(batch):
    """content_hash as one pass per dimension over every step (the pre-chunking code)."""
    from calibra_engine.metrics.twins import _GOLDEN, _mix64

    values = np.ascontiguousarray(batch.action, dtype=np.float32) + np.float32(0)
    bits = values.view(np.uint32)
    slot = batch.step_in_episode.astype(np.uint64) * np.uint64(values.shape[1]) + np.uint64(_GOLDEN)
    per_step = np.zeros(batch.n_steps, dtype=np.uint64)
    for dim in range(values.shape[1]):
        key = _mix64(slot + np.uint64(dim))
        per_step += _mix64((bits[:, dim].astype(np.uint64) << np.uint64(32)) ^ key)
    per_episode = np.add.reduceat(per_step, batch.offsets[:-1], dtype=np.uint64)
    return _mix64(per_episode ^ batch.lengths.astype(np.uint64))


def _fingerprint_one_pass(batch, n_points, scales):
    """trajectory_fingerprint over all episodes at once (the pre-chunking code)."""
    from calibra_engine.metrics.fingerprint import dataset_median

    values = batch.action
    last = (batch.lengths - 1).astype(np.float64)
    within = last[:, None] * np.linspace(0.0, 1.0, n_points)[None, :]
    below = np.floor(within)
    fraction = (within - below)[..., None]
    low = batch.offsets[:-1, None] + below.astype(np.int64)
    high = np.minimum(low + 1, batch.offsets[1:, None] - 1)
    low_values = values[low].astype(np.float64)
    samples = values[high].astype(np.float64)
    bad = ~(np.isfinite(low_values) & np.isfinite(samples)).all(axis=(1, 2))
    with np.errstate(invalid="ignore", over="ignore"):
        samples = (samples - low_values) * fraction + low_values
        samples = (samples - dataset_median(values)) / scales.action_range
    samples[bad] = np.nan
    return samples.reshape(batch.n_episodes, -1)


@given(
    episode_batches(max_episodes=8, max_length=30),
    st.integers(2, 9),
    st.sampled_from([1, 7, 64, 1 << 16]),
    st.booleans(),
)
def test_chunked_hash_and_fingerprint_equal_one_pass_bit_for_bit(
    batch, n_points, chunk_values, key_table
):
    """Cache-sized chunks (and the precomputed slot keys) change no bit of either result."""
    import calibra_engine.metrics.fingerprint as fingerprint
    import calibra_engine.metrics.twins as twins

    scales = dataset_scales(batch)
    saved = fingerprint._CHUNK_VALUES, twins._CHUNK_VALUES, twins._KEY_TABLE_VALUES
    try:
        fingerprint._CHUNK_VALUES = twins._CHUNK_VALUES = chunk_values
        twins._KEY_TABLE_VALUES = saved[2] if key_table else 0
        hashes = content_hash(batch)
        rows = trajectory_fingerprint(batch, n_points=n_points, scales=scales)
    finally:
        fingerprint._CHUNK_VALUES, twins._CHUNK_VALUES, twins._KEY_TABLE_VALUES = saved
    np.testing.assert_array_equal(hashes, _hash_one_pass(batch))
    np.testing.assert_array_equal(rows, _fingerprint_one_pass(batch, n_points, scales))
