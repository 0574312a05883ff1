"""Coverage metrics: marginal entropy (and its bootstrap), PCA explained variance, novelty."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.errors import OptionError
from calibra_engine.metrics.coverage import (
    action_entropy_bits,
    entropy_bits_from_counts,
    entropy_bootstrap,
    episode_novelty,
    histogram_counts,
    marginal_histograms,
    pca_explained_variance,
    state_entropy_bits,
)
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.stats import resample_counts
from tests.strategies import batch_from_episodes, episode_batches


def _uniform_levels(n_levels: int, n_repeats: int) -> np.ndarray:
    return np.tile(np.arange(n_levels) + 0.5, n_repeats)


def test_uniform_over_k_bins_is_log2_k_bits():
    # Levels 0.5..3.5, 50 of each: the 0.5/99.5 percentiles are 0.5 and 3.5, so 4 bins of
    # width 0.75 hold one level each -> p = 1/4 -> exactly 2 bits.
    values = _uniform_levels(4, 50)
    batch = batch_from_episodes([values[:120], values[120:]])
    result = action_entropy_bits(batch, n_bins=4)
    assert result.per_dim_bits.tolist() == [2.0]
    assert result.mean_bits == 2.0


def test_golden_two_dims_one_constant():
    # dim 0: two levels, half each, on 32 bins -> bins 0 and 31 -> 1 bit. dim 1 constant -> 0.
    values = np.column_stack([np.tile([0.0, 1.0], 40), np.full(80, 7.0)])
    result = action_entropy_bits(batch_from_episodes([values]))
    np.testing.assert_array_equal(result.per_dim_bits, [1.0, 0.0])
    assert result.mean_bits == 0.5


def test_entropy_is_scale_free_and_ignores_non_finite():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(500, 2))
    scaled = values * [1000.0, 0.001] + 5.0
    with_nan = np.vstack([values, [[np.nan, np.inf]]])
    bits = action_entropy_bits(batch_from_episodes([values])).per_dim_bits
    np.testing.assert_allclose(
        action_entropy_bits(batch_from_episodes([scaled])).per_dim_bits, bits
    )
    np.testing.assert_allclose(
        action_entropy_bits(batch_from_episodes([with_nan])).per_dim_bits, bits
    )
    assert 4.0 < bits.min() < 5.0  # a Gaussian on 32 bins over ±2.6σ: ~4.6 bits


def _reference_histograms(batch, n_bins):
    low, high = np.percentile(batch.action, [0.5, 99.5], axis=0)
    out = np.zeros((batch.n_episodes, batch.action.shape[1], n_bins), dtype=np.int64)
    for e in range(batch.n_episodes):
        for d in range(batch.action.shape[1]):
            x = batch.action[batch.episode_rows(e), d].astype(np.float64)
            clipped = np.clip(x, low[d], high[d])
            out[e, d] = np.histogram(clipped, bins=n_bins, range=(low[d], high[d]))[0]
    return out


@given(episode_batches(min_length=2), st.integers(2, 40))
def test_histograms_match_reference_loop(batch, n_bins):
    histograms = marginal_histograms(batch, n_bins=n_bins)
    reference = _reference_histograms(batch, n_bins)
    # np.histogram and the vectorized floor may disagree for a value exactly on an inner
    # bin edge; allow at most one step per dimension to move to the neighbouring bin.
    assert np.abs(histograms.counts - reference).sum() <= 2 * batch.action.shape[1]
    expected = np.broadcast_to(batch.lengths[:, None], histograms.counts.shape[:2])
    np.testing.assert_array_equal(histograms.counts.sum(axis=2), expected)


@given(episode_batches(min_episodes=2), st.randoms(use_true_random=False))
def test_permuting_episodes_permutes_counts_and_keeps_entropy(batch, random):
    order = list(range(batch.n_episodes))
    random.shuffle(order)
    permuted = batch.select(order)
    np.testing.assert_array_equal(
        marginal_histograms(permuted).counts, marginal_histograms(batch).counts[order]
    )
    np.testing.assert_allclose(
        action_entropy_bits(permuted).per_dim_bits, action_entropy_bits(batch).per_dim_bits
    )


def test_entropy_from_counts_edge_cases():
    np.testing.assert_allclose(entropy_bits_from_counts([[1, 1, 1, 1], [8, 0, 0, 0]]), [2.0, 0.0])
    assert np.isnan(entropy_bits_from_counts([0, 0, 0]))


def test_state_entropy_none_without_state_and_bins_checked():
    batch = batch_from_episodes([np.arange(10.0)])
    assert state_entropy_bits(batch) is None
    with_state = batch_from_episodes([np.arange(10.0)], states=[np.tile([0.0, 1.0], 5)[:, None]])
    assert state_entropy_bits(with_state).per_dim_bits.tolist() == [1.0]
    with pytest.raises(OptionError, match="n_bins must be at least 1; found 0"):
        action_entropy_bits(batch, n_bins=0)


def test_entropy_bootstrap_wiring_matches_a_manual_resample():
    rng = np.random.default_rng(1)
    episodes = [rng.normal(loc=e % 3, size=(40, 2)) for e in range(12)]
    batch = batch_from_episodes(episodes)
    ci = entropy_bootstrap(batch, n_resamples=200, rng=9)
    plain = action_entropy_bits(batch)
    np.testing.assert_allclose(ci.per_dim_bits.estimate, plain.per_dim_bits)
    assert ci.mean_bits.estimate == pytest.approx(plain.mean_bits)
    # Recompute the same 200 resamples by hand: pooled counts = counts row @ histograms.
    counts = marginal_histograms(batch).counts
    manual = []
    for chunk in resample_counts(12, n_resamples=200, rng=np.random.default_rng(9)):
        for row in chunk:
            pooled = np.tensordot(row, counts, axes=1)
            manual.append(entropy_bits_from_counts(pooled).mean())
    low, high = np.percentile(manual, [2.5, 97.5])
    assert ci.mean_bits.low == pytest.approx(low, abs=1e-5)
    assert ci.mean_bits.high == pytest.approx(high, abs=1e-5)
    assert ci.mean_bits.seed == 9 and ci.per_dim_bits.low.shape == (2,)
    assert (ci.per_dim_bits.low <= ci.per_dim_bits.high).all()


def test_entropy_bootstrap_constant_episodes_have_zero_width():
    batch = batch_from_episodes([np.tile([0.0, 1.0], 20) for _ in range(6)])
    ci = entropy_bootstrap(batch, n_resamples=100)
    assert ci.mean_bits.estimate == ci.mean_bits.low == ci.mean_bits.high == 1.0


def _unit_range(n_dims):
    return DatasetScales(1 / 30, np.ones(n_dims), np.ones(n_dims))


def test_pca_collinear_points_first_component_is_one():
    t = np.linspace(-1, 1, 50)[:, None]
    line = t * np.array([[1.0, 2.0, -3.0]]) + 4.0
    variance = pca_explained_variance(batch_from_episodes([line]), scales=_unit_range(3))
    np.testing.assert_allclose(variance, [1.0, 0.0, 0.0], atol=1e-12)


def test_pca_square_grid_splits_evenly_and_respects_range_normalization():
    grid = np.array([[x, y] for x in (0.0, 1.0) for y in (0.0, 1.0)] * 5)
    np.testing.assert_allclose(
        pca_explained_variance(batch_from_episodes([grid]), scales=_unit_range(2)), [0.5, 0.5]
    )
    # Stretch y by 10 in raw units but divide by a range of 10: still an even split.
    stretched = grid * [1.0, 10.0]
    scales = DatasetScales(1 / 30, np.ones(2), np.array([1.0, 10.0]))
    np.testing.assert_allclose(
        pca_explained_variance(batch_from_episodes([stretched]), scales=scales), [0.5, 0.5]
    )


def test_pca_degenerate_inputs():
    constant = batch_from_episodes([np.ones((10, 3))])
    assert np.isnan(pca_explained_variance(constant, n_components=2)).all()
    assert pca_explained_variance(constant, n_components=9).shape == (3,)
    with pytest.raises(OptionError, match="n_components must be at least 1; found 0"):
        pca_explained_variance(constant, n_components=0)


def test_novelty_golden():
    # Points 0, 1, 2, 10 on a line: nearest distances 1, 1, 1, 8; median 1.
    points = np.array([[0.0], [1.0], [2.0], [10.0], [np.nan]])
    np.testing.assert_allclose(episode_novelty(points), [1.0, 1.0, 1.0, 8.0, np.nan])


def test_novelty_undefined_when_most_episodes_are_duplicates():
    points = np.array([[0.0, 0.0]] * 3 + [[5.0, 5.0]])
    assert np.isnan(episode_novelty(points)).all()


@pytest.mark.parametrize(("n_steps", "n_dims"), [(5_000, 3), (30, 700)])
def test_histogram_counts_match_a_reference_loop(n_steps, n_dims):
    rng = np.random.default_rng(n_dims)
    values = (rng.normal(size=(n_steps, n_dims)) * 2).astype(np.float32)
    values[3, 1], values[4, 0], values[5, 2] = np.nan, np.inf, -np.inf
    offsets = np.array([0, n_steps // 3, n_steps // 3, n_steps])  # one empty episode
    low, high = np.full(n_dims, -1.5), np.full(n_dims, 1.5)
    high[2] = low[2]  # a constant dimension: everything in bin 0
    counts = histogram_counts(values, offsets, low, high, n_bins=8)
    expected = np.zeros((3, n_dims, 8), dtype=np.int64)
    for episode in range(3):  # reference loop over episodes and dimensions
        rows = values[offsets[episode] : offsets[episode + 1]].astype(np.float64)
        for dim in range(n_dims):
            x = rows[:, dim][np.isfinite(rows[:, dim])]
            width = high[dim] - low[dim]
            bins = np.zeros(x.size, int) if width == 0 else (x - low[dim]) / width * 8
            bins = np.clip(bins, 0, 7).astype(int)
            expected[episode, dim] = np.bincount(bins, minlength=8)
    np.testing.assert_array_equal(counts, expected)


@given(
    st.integers(1, 20_000),
    st.sampled_from([1, 2, 3, 17, 18, 120]),  # past 16: all dimensions at once
    st.sampled_from(["normal", "few levels", "sorted", "reversed"]),
    st.integers(0, 2**32 - 1),
)
def test_tail_percentiles_equal_numpy_bit_for_bit(n_rows, n_dims, kind, seed):
    from calibra_engine.metrics.tail_quantiles import selected_percentiles

    rng = np.random.default_rng(seed)
    values = rng.standard_normal((n_rows, n_dims)).astype(np.float32)
    if kind == "few levels":
        values = np.round(values * 2)
    elif kind != "normal":
        values = np.sort(values, axis=0)[:: 1 if kind == "sorted" else -1]
    q = (0.5, 99.5, 0.0, 100.0, 5.0)
    found = selected_percentiles(values, q)
    expected = np.percentile(values, q, axis=0).astype(np.float64)
    for got, want in zip(found, expected, strict=True):
        np.testing.assert_array_equal(got, want)


@given(
    st.lists(st.integers(0, 40), min_size=1, max_size=60),
    st.sampled_from([1, 2, 3, 7, 18, 120]),
    st.sampled_from(["normal", "holes", "quantized", "constant"]),
    st.integers(0, 2**32 - 1),
)
def test_row_block_counts_equal_the_counts_before_13(lengths, n_dims, kind, seed):
    from tests.metrics.histograms_before_13 import histogram_counts as before_13

    rng = np.random.default_rng(seed)
    offsets = np.r_[0, np.cumsum(lengths)]
    values = (3 * rng.standard_normal((offsets[-1], n_dims))).astype(np.float32)
    if kind == "quantized":  # many values exactly on bin edges
        values = np.round(values * 4) / 4
    values[:, 0] = 1.5 if kind != "normal" else values[:, 0]  # a constant dimension
    if kind == "holes":
        values[rng.random(values.shape) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])
    low, high = np.full(n_dims, -2.0), np.full(n_dims, 2.0)
    low[0] = high[0] = 1.5 if kind != "normal" else low[0]
    if kind == "constant":
        low[:], high[:] = -1.5, 1.5
        high[-1] = low[-1]
    for n_bins in (32, 5):
        np.testing.assert_array_equal(
            histogram_counts(values, offsets, low, high, n_bins=n_bins),
            before_13(values, offsets, low, high, n_bins=n_bins),
        )


@pytest.mark.parametrize(
    ("n_steps", "n_dims"), [(70_000, 3), (40_000, 16), (5_000, 100), (3_000, 700)]
)
def test_long_row_block_counts_equal_the_counts_before_13(n_steps, n_dims):
    from calibra_engine.metrics.histograms import _percentile_range
    from tests.metrics.histograms_before_13 import histogram_counts as before_13

    rng = np.random.default_rng(n_steps)
    values = rng.standard_normal((n_steps, n_dims)).astype(np.float32)
    values[::7, 1] = np.round(values[::7, 1])
    values[5, 2], values[9, 0], values[40_000 % n_steps, 1] = np.nan, np.inf, -np.inf
    values[:, -1] = 0.25  # a constant dimension
    lengths = rng.integers(0, 300, size=n_steps // 100)
    offsets = np.r_[0, np.cumsum(lengths)]
    offsets = np.r_[offsets[offsets < n_steps], n_steps]
    low, high = _percentile_range(values)
    np.testing.assert_array_equal(
        histogram_counts(values, offsets, low, high), before_13(values, offsets, low, high)
    )


@given(
    st.integers(1, 20_000),
    st.sampled_from([1, 2, 18]),
    st.sampled_from(["normal", "few levels", "sorted", "periodic"]),
    st.integers(0, 2**32 - 1),
)
def test_bracketed_median_equals_numpy_bit_for_bit(n_rows, n_dims, kind, seed):
    from calibra_engine.metrics.tail_quantiles import selected_median

    rng = np.random.default_rng(seed)
    values = rng.standard_normal((n_rows, n_dims)).astype(np.float32)
    if kind == "few levels":
        values = np.round(values * 2)
    elif kind == "sorted":
        values = np.sort(values, axis=0)
    elif kind == "periodic":  # period = the sample stride: a misleading sample
        values = np.tile(values[:2], (n_rows, 1))[:n_rows]
    expected = np.median(values, axis=0).astype(np.float64)
    np.testing.assert_array_equal(selected_median(values), expected)


@given(
    st.lists(st.integers(0, 40), min_size=1, max_size=60),
    st.sampled_from([1, 3, 7, 18]),
    st.integers(1, 9),
    st.sampled_from([8, 64, 1 << 15]),
    st.integers(0, 2**32 - 1),
)
def test_grouped_counts_are_the_per_episode_counts_summed_by_group(
    lengths, n_dims, n_groups, chunk_rows, seed
):
    import calibra_engine.metrics.histograms as histograms

    rng = np.random.default_rng(seed)
    offsets = np.r_[0, np.cumsum(lengths)]
    values = (3 * rng.standard_normal((offsets[-1], n_dims))).astype(np.float32)
    values[rng.random(values.shape) < 0.05] = np.nan
    low, high = np.full(n_dims, -2.0), np.full(n_dims, 2.0)
    groups = rng.integers(0, n_groups, size=len(lengths))  # any order, empty groups too
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(histograms, "_CHUNK_ROWS", chunk_rows)  # small: the direct path
        per_episode = histogram_counts(values, offsets, low, high)
        grouped = histogram_counts(values, offsets, low, high, groups=groups, n_groups=n_groups)
    expected = np.zeros((n_groups, n_dims, 32), dtype=np.int64)
    np.add.at(expected, groups, per_episode)
    assert grouped.shape == (n_groups, n_dims, 32)
    np.testing.assert_array_equal(grouped, expected)


@pytest.mark.parametrize(("n_episodes", "length"), [(6_000, 12), (2_500, 30)])
def test_entropy_counted_into_bootstrap_blocks_equals_the_per_episode_bootstrap(n_episodes, length):
    from calibra_engine.audit.coverage_summary import coverage_summaries, entropy_summary
    from calibra_engine.metrics.scales import dataset_scales

    rng = np.random.default_rng(n_episodes)
    episodes = [
        np.cumsum(rng.normal(0, 0.1, size=(length, 3)), axis=0).astype(np.float32)
        for _ in range(n_episodes)
    ]
    batch = batch_from_episodes(episodes)
    counts = marginal_histograms(batch).counts
    per_episode = entropy_summary(counts, "action", n_resamples=200, rng=0)
    blocked = coverage_summaries(batch, scales=dataset_scales(batch), n_resamples=200)
    assert blocked["action_entropy_bits"] == per_episode
