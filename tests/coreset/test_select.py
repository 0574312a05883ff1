"""Tests for coreset selection orders: golden picks, reference loops, invariants, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.coreset.baselines import knn_similarity
from calibra_engine.coreset.select import (
    approximate_greedy_permutation,
    coverage_mean_distance,
    facility_location_order,
    greedy_permutation,
    herding_order,
    kcenter_radius,
    quality_order,
    random_order,
    select_order,
)
from calibra_engine.errors import OptionError


def reference_order(features, start, n_select):
    """The plain one-point-at-a-time farthest-point loop (obviously correct, O(n·k·d))."""
    order = [start]
    min_sq = ((features - features[start]) ** 2).sum(1)
    radius = [np.sqrt(min_sq.max())]
    for _ in range(n_select - 1):
        pick = int(min_sq.argmax())
        order.append(pick)
        np.minimum(min_sq, ((features - features[pick]) ** 2).sum(1), out=min_sq)
        radius.append(np.sqrt(min_sq.max()))
    return np.array(order), np.array(radius)


def clustered(n, *, d=16, n_clusters=20, seed=0):
    rng = np.random.default_rng(seed)
    centers = rng.normal(0.0, 4.0, (n_clusters, d))
    label = rng.integers(0, n_clusters, n)
    return (
        centers[label]
        + rng.normal(0.0, 1.0, (n, d)) * rng.uniform(0.3, 1.5, n_clusters)[label, None]
    )


def test_golden_line_from_zero_picks_ten_then_five():
    # Points 0..10 on a line from 0: farthest is 10 (distance 10), then 5, the unique
    # maximiser of min(x, 10 - x) = 5.
    points = np.arange(11.0)[:, None]
    result = greedy_permutation(points, start=0, n_select=3)
    assert result.order[:3].tolist() == [0, 10, 5]
    # radius after {0}: 10; after {0, 10}: 5 (point 5); after {0, 10, 5}: 2 (points 2, 3, 7, 8).
    np.testing.assert_allclose(result.radius, [10.0, 5.0, 2.0])


def test_default_start_is_row_nearest_the_mean():
    # Mean of 0, 1, 2, 10 is 3.25; nearest row is 2.0 (index 2).
    points = np.array([[0.0], [1.0], [2.0], [10.0]])
    assert greedy_permutation(points).order[0] == 2


@pytest.mark.parametrize(
    ("seed", "n", "d", "k"),
    [(0, 300, 2, 300), (1, 2000, 5, 700), (2, 1500, 16, 400), (3, 5000, 8, 900)],
)
def test_exact_matches_reference_loop(seed, n, d, k):
    features = np.random.default_rng(seed).normal(size=(n, d))
    expected_order, expected_radius = reference_order(features, 7, k)
    result = greedy_permutation(features, start=7, n_select=k)
    np.testing.assert_array_equal(result.order, expected_order)
    np.testing.assert_allclose(result.radius, expected_radius, rtol=1e-12)
    assert result.order.dtype == np.int64


@given(seed=st.integers(0, 2**16), n=st.integers(2, 120), d=st.integers(1, 6), data=st.data())
def test_greedy_invariants(seed, n, d, data):
    features = np.random.default_rng(seed).normal(size=(n, d))
    start = data.draw(st.integers(0, n - 1))
    small = data.draw(st.integers(1, n))
    full = greedy_permutation(features, start=start)
    prefix = greedy_permutation(features, start=start, n_select=small)
    np.testing.assert_array_equal(prefix.order, full.order[:small])  # prefix independence
    assert sorted(full.order.tolist()) == list(range(n))  # a permutation
    assert full.order[0] == start
    assert np.all(np.diff(full.radius) <= 0.0)
    assert full.radius[-1] == 0.0  # every row selected


def test_duplicates_still_give_distinct_indices():
    # Rows 0 and 2 and rows 1 and 3 coincide; after picking one of each pair the radius is 0
    # and the two remaining duplicates follow.
    points = np.array([[0.0], [1.0], [0.0], [1.0]])
    result = greedy_permutation(points, start=0)
    assert sorted(result.order.tolist()) == [0, 1, 2, 3]
    np.testing.assert_allclose(result.radius, [1.0, 0.0, 0.0, 0.0])


def test_approx_radius_within_ten_percent_of_exact_on_clusters():
    features = clustered(5000, seed=4)
    exact = greedy_permutation(features, n_select=1500)
    approx = approximate_greedy_permutation(features, n_select=1500)
    assert np.unique(approx.order).size == 1500
    ratio = kcenter_radius(features, approx.order) / kcenter_radius(features, exact.order)
    assert ratio <= 1.10
    # the reported radius is an upper bound on the true covering radius
    assert approx.radius[-1] >= kcenter_radius(features, approx.order)
    # prefixes are good coresets too
    prefix_ratio = kcenter_radius(features, approx.order[:300]) / exact.radius[299]
    assert prefix_ratio <= 1.10


def test_approx_with_groups_keeps_start_and_distinct_order():
    features = clustered(3000, seed=5)
    approx = approximate_greedy_permutation(features, n_select=900, group_size=500, start=11)
    assert approx.order[0] == 11
    assert np.unique(approx.order).size == 900
    assert np.all(np.diff(approx.radius) <= 0.0)
    assert kcenter_radius(features, approx.order) <= approx.radius[-1]


def test_approx_golden_line_with_two_candidates_per_round():
    # Line 0..10 from 0, at most 2 candidates a round (group_size=2). Round thresholds are
    # R / 1.05: {10} (10 ≥ 9.5; 9 < 9.5), then {5} (min(x, 10 - x) = 5 ≥ 4.76), then two of the
    # four points at distance 2 ({2, 3} and {7, 8}; 1 apart, so one of each pair). The radius
    # bound before a pick is that round's R: 10, 5, 2; after five picks every point is ≤ 1 away.
    points = np.arange(11.0)[:, None]
    result = approximate_greedy_permutation(points, start=0, n_select=11, group_size=2)
    assert result.order[:3].tolist() == [0, 10, 5]
    np.testing.assert_allclose(result.radius[:3], [10.0, 5.0, 2.0])
    assert {int(result.order[3]), int(result.order[4])} in ({2, 7}, {2, 8}, {3, 7}, {3, 8})
    assert kcenter_radius(points, result.order[:5]) == 1.0
    assert sorted(result.order.tolist()) == list(range(11))
    assert result.radius[-1] == 0.0


def test_approx_duplicates_come_last_with_zero_radius():
    # Rows 0/2 and 1/3 coincide. From row 0 the only positive distance is 1 (rows 1 and 3,
    # 0 apart, so one is picked); the two remaining rows are duplicates of picks: radius 0.
    points = np.array([[0.0], [1.0], [0.0], [1.0]])
    result = approximate_greedy_permutation(points, start=0, n_select=4)
    assert result.order[0] == 0 and result.order[1] in (1, 3)
    assert sorted(result.order.tolist()) == [0, 1, 2, 3]
    np.testing.assert_allclose(result.radius, [1.0, 0.0, 0.0, 0.0])


@given(seed=st.integers(0, 2**16), n=st.integers(2, 80), d=st.integers(1, 6), data=st.data())
def test_approx_invariants_and_prefix_bounds(seed, n, d, data):
    features = np.random.default_rng(seed).normal(size=(n, d))
    start = data.draw(st.integers(0, n - 1))
    cap = data.draw(st.integers(2, 10))
    result = approximate_greedy_permutation(features, n_select=n, start=start, group_size=cap)
    assert sorted(result.order.tolist()) == list(range(n))
    assert result.order[0] == start
    assert np.all(np.diff(result.radius) <= 0.0)
    for i in (0, n // 3, n // 2, n - 2):
        # radius[i] bounds the covering radius of every prefix (rounding slack 1e-12)
        assert result.radius[i] >= kcenter_radius(features, result.order[: i + 1]) - 1e-12
    assert result.radius[-1] == 0.0


@pytest.mark.slow  # 20,000 points x 6,000 picks, exact and approximate: the issue #3 budget check
def test_approx_prefixes_at_ten_and_thirty_percent_within_budget():
    # Issue #3 budget: covering radius ≤ 1.10x the exact greedy one, for each prefix asked.
    features = clustered(20_000, seed=8)
    exact = greedy_permutation(features, start=0, n_select=6_000)
    approx = approximate_greedy_permutation(features, start=0, n_select=6_000)
    for k in (2_000, 6_000):
        assert kcenter_radius(features, approx.order[:k]) <= 1.10 * exact.radius[k - 1]
        assert approx.radius[k - 1] >= kcenter_radius(features, approx.order[:k])


def test_approx_bad_options_name_the_values():
    features = np.zeros((5, 2))
    with pytest.raises(OptionError, match=r"eps > 0; found eps=0\.0"):
        approximate_greedy_permutation(features, n_select=2, eps=0.0)
    with pytest.raises(OptionError, match="group_size ≥ 2; found group_size=1"):
        approximate_greedy_permutation(features, n_select=2, group_size=1)


def test_select_order_switches_on_threshold():
    features = np.random.default_rng(6).normal(size=(400, 3))
    exact = greedy_permutation(features, n_select=50)
    np.testing.assert_array_equal(select_order(features, n_select=50).order, exact.order)
    approx = approximate_greedy_permutation(features, n_select=50)
    auto_approx = select_order(features, n_select=50, exact_max_n=100)
    np.testing.assert_array_equal(auto_approx.order, approx.order)
    with pytest.raises(OptionError, match="'fast'"):
        select_order(features, n_select=5, method="fast")


def test_kcenter_radius_and_coverage_golden():
    # Points 0, 1, 4 with {0} selected: distances 0, 1, 4 -> radius 4, mean 5/3.
    points = np.array([[0.0], [1.0], [4.0]])
    assert kcenter_radius(points, [0]) == 4.0
    assert coverage_mean_distance(points, [0]) == pytest.approx(5.0 / 3.0)
    assert kcenter_radius(points, [0, 2]) == 1.0


def dense_greedy_facility_location(similarity, n_select):
    """Plain greedy on the dense similarity (n=60), lowest index on ties."""
    dense = similarity.toarray()
    covered = np.zeros(dense.shape[0])
    order = []
    for _ in range(n_select):
        gains = np.maximum(dense - covered[:, None], 0.0).sum(0)
        gains[order] = -1.0
        best = int(gains.argmax())
        order.append(best)
        covered = np.maximum(covered, dense[:, best])
    return np.array(order)


def test_facility_location_matches_dense_greedy():
    features = np.random.default_rng(7).normal(size=(60, 3))
    similarity = knn_similarity(features, n_neighbors=8)
    expected = dense_greedy_facility_location(similarity, 25)
    np.testing.assert_array_equal(
        facility_location_order(features, n_select=25, n_neighbors=8), expected
    )


def test_herding_first_pick_nearest_mean_and_then_balances():
    # Mean 0: first pick is the origin (index 2); then +1 and -1 alternate to keep the mean at 0.
    points = np.array([[-1.0], [1.0], [0.0], [5.0], [-5.0]])
    order = herding_order(points, n_select=3)
    assert order[0] == 2
    assert sorted(order[1:].tolist()) == [0, 1]


def test_random_and_quality_orders():
    order = random_order(10, n_select=4, rng=3)
    np.testing.assert_array_equal(order, random_order(10, n_select=4, rng=3))
    assert np.unique(order).size == 4
    assert quality_order([0.2, 0.9, 0.9, 0.1], n_select=3).tolist() == [1, 2, 0]


@pytest.mark.parametrize("n_select", [0, -1, 11])
def test_bad_n_select_names_the_numbers(n_select):
    features = np.zeros((10, 2))
    with pytest.raises(OptionError, match=rf"1 ≤ n_select ≤ 10.*found {n_select}"):
        greedy_permutation(features, n_select=n_select)
    with pytest.raises(OptionError, match=rf"found {n_select}"):
        random_order(10, n_select=n_select)


def test_nan_features_name_the_row():
    features = np.zeros((5, 2))
    features[3, 1] = np.nan
    for call in (
        lambda: greedy_permutation(features),
        lambda: approximate_greedy_permutation(features, n_select=2),
        lambda: herding_order(features, n_select=2),
        lambda: facility_location_order(features, n_select=2),
    ):
        with pytest.raises(OptionError, match="row 3"):
            call()
    with pytest.raises(OptionError, match="row 1"):
        quality_order([0.1, np.nan], n_select=1)


def test_bad_start():
    with pytest.raises(OptionError, match="start=9"):
        greedy_permutation(np.zeros((4, 1)), start=9)
