"""Bootstrap CIs over episodes: golden values, invariants, a reference loop, coverage, speed."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.errors import OptionError
from calibra_engine.stats import (
    bootstrap_diff_ci,
    bootstrap_mean_ci,
    bootstrap_statistic_ci,
    resample_counts,
)


def test_two_values_golden_interval():
    # Resampled means of [0, 1] are 0, 0.5 or 1 with P = 1/4, 1/2, 1/4, so the 2.5th and
    # 97.5th percentiles of 1000 resamples are exactly 0 and 1 (about 250 of each).
    ci = bootstrap_mean_ci(np.array([0.0, 1.0]), rng=3)
    assert (ci.estimate, ci.low, ci.high) == (0.5, 0.0, 1.0)
    assert (ci.n_resamples, ci.seed, ci.confidence, ci.n_episodes) == (1000, 3, 0.95, 2)


def test_constant_input_has_exactly_zero_width():
    ci = bootstrap_mean_ci(np.full(37, 3.3))
    assert ci.estimate == ci.low == ci.high == 3.3


def test_bounds_bracket_the_estimate_for_skewed_data():
    values = np.random.default_rng(1).exponential(size=200)
    ci = bootstrap_mean_ci(values)
    assert ci.low < ci.estimate < ci.high
    assert ci.estimate == pytest.approx(values.mean(), rel=1e-12)


def test_seed_makes_it_repeatable_and_generators_record_no_seed():
    values = np.random.default_rng(2).normal(size=50)
    assert bootstrap_mean_ci(values, rng=7) == bootstrap_mean_ci(values, rng=7)
    assert bootstrap_mean_ci(values, rng=7).low != bootstrap_mean_ci(values, rng=8).low
    assert bootstrap_mean_ci(values, rng=np.random.default_rng(7)).seed is None


def test_chunk_size_does_not_change_the_result():
    values = np.random.default_rng(3).normal(size=(40, 3))
    a = bootstrap_mean_ci(values, chunk_size=7)
    b = bootstrap_mean_ci(values)
    # same draws; only the BLAS summation order differs (last-bit rounding)
    np.testing.assert_allclose(a.low, b.low, rtol=1e-12)
    np.testing.assert_allclose(a.high, b.high, rtol=1e-12)


def test_non_finite_episodes_are_excluded():
    # Dropping NaN/inf first leaves [1, 3]: the same draws as bootstrapping [1, 3] itself.
    with_bad = bootstrap_mean_ci(np.array([1.0, np.nan, 3.0, np.inf]))
    clean = bootstrap_mean_ci(np.array([1.0, 3.0]))
    assert with_bad == clean
    assert clean.estimate == 2.0


def test_all_nan_gives_nan_without_warning():
    ci = bootstrap_mean_ci(np.full(5, np.nan))
    assert np.isnan([ci.estimate, ci.low, ci.high]).all()
    assert ci.n_episodes == 0


@pytest.mark.parametrize("n_columns", [2, 3])  # 2: gathered sums, 3: count matrix @ values
def test_columns_match_one_dimensional_calls(n_columns):
    values = np.random.default_rng(4).normal(size=(30, n_columns))
    both = bootstrap_mean_ci(values, rng=5)
    for column in range(n_columns):
        one = bootstrap_mean_ci(values[:, column], rng=5)
        assert both.low[column] == pytest.approx(one.low, abs=1e-12)
        assert both.high[column] == pytest.approx(one.high, abs=1e-12)


def test_column_with_nan_excludes_only_its_own_entries():
    values = np.random.default_rng(5).normal(size=(20, 2))
    values[:5, 1] = np.nan
    ci = bootstrap_mean_ci(values)
    np.testing.assert_array_equal(ci.n_episodes, [20, 15])
    assert ci.estimate[1] == pytest.approx(values[5:, 1].mean(), rel=1e-12)


def _reference_means(values: np.ndarray, seed: int, n_resamples: int) -> np.ndarray:
    """Slow, obvious bootstrap: for each count row, repeat each episode that many times."""
    out = []
    for counts in resample_counts(
        values.size, n_resamples=n_resamples, rng=np.random.default_rng(seed)
    ):
        for row in counts:
            out.append(np.repeat(values, row.astype(int)).mean())
    return np.array(out)


@given(
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=30),
    st.integers(0, 2**31 - 1),
)
def test_matches_reference_loop(raw, seed):
    values = np.array(raw)
    means = _reference_means(values, seed, 200)
    ci = bootstrap_mean_ci(values, n_resamples=200, rng=seed)
    low, high = np.percentile(means, [2.5, 97.5])
    assert ci.low == pytest.approx(low, abs=1e-9)
    assert ci.high == pytest.approx(high, abs=1e-9)
    assert ci.low <= ci.high


def test_resample_counts_rows_are_multinomial_draws():
    chunks = list(resample_counts(50, n_resamples=300, rng=np.random.default_rng(0)))
    counts = np.concatenate(chunks)
    assert counts.shape == (300, 50)
    np.testing.assert_array_equal(counts.sum(axis=1), 50)
    # E[count] = 1 per episode; the mean over 300 × 50 draws is within ±0.05 (sd ≈ 0.008).
    assert counts.mean() == 1.0
    assert counts.var() == pytest.approx(1 - 1 / 50, abs=0.05)  # multinomial variance


def test_coverage_of_normal_means():
    # 200 trials of 40 normal episodes: the 95% interval holds the true mean 0 in ~95%.
    rng = np.random.default_rng(11)
    hits = 0
    for trial in range(200):
        ci = bootstrap_mean_ci(rng.normal(size=40), n_resamples=400, rng=trial)
        hits += ci.low <= 0.0 <= ci.high
    assert 0.88 <= hits / 200 <= 0.99


@pytest.mark.slow  # a timing budget at 100k episodes: a benchmark, run with the full suite
def test_100k_episodes_in_under_two_seconds():
    # CPU time of this process, not wall time: parallel test runs on a shared machine must
    # not make it flaky (measured ~0.7 s on a 2-core machine).
    values = np.random.default_rng(0).normal(size=100_000)
    start = time.process_time()
    ci = bootstrap_mean_ci(values)
    assert time.process_time() - start < 2.0
    # Standard error 1/sqrt(1e5) ≈ 0.0032: the 95% interval is about ±0.0062 wide.
    assert ci.high - ci.low == pytest.approx(2 * 1.96 / np.sqrt(100_000), rel=0.15)


def test_diff_golden_and_independent():
    # mean(a*) ∈ {0, 0.5, 1} (P 1/4, 1/2, 1/4), b is constant 5: diff ∈ {-5, -4.5, -4}.
    ci = bootstrap_diff_ci(np.array([0.0, 1.0]), np.full(8, 5.0))
    assert (ci.estimate, ci.low, ci.high, ci.n_episodes) == (-4.5, -5.0, -4.0, 10)


def test_diff_rejects_mismatched_columns():
    with pytest.raises(OptionError, match=r"same columns; found shapes \(4, 2\) and \(4,\)"):
        bootstrap_diff_ci(np.zeros((4, 2)), np.zeros(4))


def test_statistic_ci_of_sum_ratio_equals_mean_ci():
    # sum(w·v) / sum(w·1) is the resampled mean: identical draws, identical interval.
    values = np.random.default_rng(6).normal(size=60)
    ratio = bootstrap_statistic_ci(
        np.column_stack([values, np.ones(60)]), lambda pooled: pooled[:, 0] / pooled[:, 1], rng=2
    )
    mean = bootstrap_mean_ci(values, rng=2)
    assert ratio.estimate == pytest.approx(mean.estimate, abs=1e-12)
    assert ratio.low == pytest.approx(mean.low, abs=1e-12)
    assert ratio.high == pytest.approx(mean.high, abs=1e-12)


def test_statistic_ci_vector_statistic_returns_arrays():
    counts = np.array([[1.0, 1.0], [3.0, 1.0]])
    ci = bootstrap_statistic_ci(counts, lambda pooled: pooled / pooled.sum(axis=1, keepdims=True))
    # Pooled shares are (4/6, 2/6) on all data; resamples give {(1/2,1/2), (4/6,2/6), (3/4,1/4)}.
    np.testing.assert_allclose(ci.estimate, [4 / 6, 2 / 6])
    np.testing.assert_allclose(ci.low, [0.5, 0.25])
    np.testing.assert_allclose(ci.high, [0.75, 0.5])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_resamples": 0}, "n_resamples must be at least 1; found 0"),
        ({"confidence": 1.5}, r"confidence must be in \(0, 1\); found 1.5"),
    ],
)
def test_option_errors(kwargs, message):
    with pytest.raises(OptionError, match=message):
        bootstrap_mean_ci(np.ones(3), **kwargs)


def test_three_dimensional_values_are_rejected():
    with pytest.raises(OptionError, match=r"found \(2, 2, 2\)"):
        bootstrap_mean_ci(np.ones((2, 2, 2)))


def test_block_sums_keep_totals_and_bootstrap_width():
    from calibra_engine.stats import block_sums, bootstrap_statistic_ci

    rng = np.random.default_rng(5)
    values = rng.exponential(size=(10_000, 1))
    table = np.hstack([values, np.ones_like(values)])  # (sum, count) -> mean
    blocks = block_sums(table, rng=np.random.default_rng(0), max_blocks=2000)
    assert blocks.shape == (2000, 2)
    np.testing.assert_allclose(blocks.sum(axis=0), table.sum(axis=0))
    ci = bootstrap_statistic_ci(table, lambda pooled: pooled[:, 0] / pooled[:, 1], rng=1)
    # standard error of the mean of Exp(1) over 10k episodes is 0.01: 95% width ~ 0.039
    assert ci.high - ci.low == pytest.approx(3.92 * values.std() / 100, rel=0.15)
    assert ci.low <= ci.estimate <= ci.high


def test_statistic_evaluated_once_per_distinct_resample_matches_every_resample():
    """Few episodes repeat resamples; the interval equals a plain loop over all of them."""
    from calibra_engine.stats import bootstrap_statistic_ci, resample_counts

    table = np.array([[3.0, 1.0], [5.0, 2.0], [1.0, 4.0], [7.0, 1.0]])
    calls = []

    def ratio(pooled):
        calls.append(pooled.shape[0])
        return pooled[:, 0] / pooled[:, 1]

    ci = bootstrap_statistic_ci(table, ratio, n_resamples=500, rng=9)
    weights = next(resample_counts(4, n_resamples=500, rng=np.random.default_rng(9)))
    samples = np.sort((weights @ table)[:, 0] / (weights @ table)[:, 1])
    assert (ci.low, ci.high) == pytest.approx(tuple(np.percentile(samples, [2.5, 97.5])))
    assert sum(calls) - 1 <= 35  # the estimate, then at most C(7, 4) distinct resamples
    chunked = bootstrap_statistic_ci(table, ratio, n_resamples=500, rng=9, chunk_size=3)
    assert (chunked.low, chunked.high) == (ci.low, ci.high)


@pytest.mark.parametrize(("n_rows", "width"), [(2001, 1), (7777, 3), (30_000, 224)])
def test_block_sums_in_chunks_equal_one_gather_bit_for_bit(n_rows, width):
    from calibra_engine.stats import block_sums

    table = (np.random.default_rng(n_rows).random((n_rows, width)) * 100).astype(np.float32)
    order = np.random.default_rng(5).permutation(n_rows)
    starts = np.linspace(0, n_rows, 2001).astype(np.int64)[:-1]
    expected = np.add.reduceat(table[order], starts, axis=0)
    np.testing.assert_array_equal(block_sums(table, rng=np.random.default_rng(5)), expected)


def test_a_table_summed_into_bootstrap_blocks_gives_the_per_episode_interval():
    from calibra_engine.stats import bootstrap_blocks, bootstrap_statistic_ci

    table = np.random.default_rng(3).integers(0, 9, size=(5_000, 4)).astype(np.float32)
    share = lambda pooled: pooled[:, 0] / pooled.sum(axis=1)  # noqa: E731
    expected = bootstrap_statistic_ci(table, share, n_resamples=300, rng=4)
    blocks = bootstrap_blocks(5_000, rng=4)
    summed = np.zeros((blocks.n_blocks, 4), dtype=np.float32)
    np.add.at(summed, blocks.of_episode, table)
    assert bootstrap_statistic_ci(summed, share, n_resamples=300, blocks=blocks) == expected
    assert bootstrap_blocks(2_000, rng=4) is None  # few enough: resampled one by one
    with pytest.raises(OptionError, match="expected a table of 2000 block rows; found 3"):
        bootstrap_statistic_ci(summed[:3], share, blocks=bootstrap_blocks(5_000, rng=4))
