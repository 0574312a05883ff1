"""Coreset plans: keep arithmetic, prefix property, rejection reasons, strategies, auto rule."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.coreset.influence import weighted_farthest_point_order
from calibra_engine.coreset.plan import STRATEGIES, n_for_keep, plan_coreset
from calibra_engine.coreset.select import greedy_permutation, kcenter_radius
from calibra_engine.coreset.summary import coreset_summary, reason_kinds
from calibra_engine.errors import OptionError
from calibra_engine.reports import DiagnosticReport, EpisodeResult, Flag
from tests.coreset.test_features import make_batch, wavy_batch


def clean_report(n: int, **verdicts: str) -> DiagnosticReport:
    """All PASS except positions named p<i>=VERDICT (flag: frozen_block FAIL / idle WARN)."""
    episodes = []
    for i in range(n):
        verdict = verdicts.get(f"p{i}", "PASS")
        kind = {"FAIL": "frozen_block", "WARN": "idle"}.get(verdict)
        claim = {"FAIL": "faults.frozen_rate", "WARN": "task.idle_rate"}.get(verdict)
        flags = () if kind is None else (Flag(kind, i, verdict, 1.0, 0.1, claim, "m"),)
        episodes.append(EpisodeResult(i, 40, verdict, flags))
    return DiagnosticReport(dataset={}, metrics={}, episodes=episodes, per_episode={})


@pytest.mark.parametrize(
    ("keep", "n", "expected"),
    [(0.3, 55, 17), (0.3, 4, 1), (0.5, 5, 3), (1.0, 7, 7), (0.01, 10, 1), (5, 10, 5), (10, 10, 10)],
)
def test_n_for_keep(keep, n, expected):
    # fractions round half up (0.3·55 = 16.5 -> 17, 0.5·5 = 2.5 -> 3) with a minimum of 1
    assert n_for_keep(keep, n) == expected


@pytest.mark.parametrize("keep", [0, 11, -1, 0.0, -0.2, 1.5, True])
def test_n_for_keep_rejects_out_of_range(keep):
    with pytest.raises(OptionError, match="keep must be"):
        n_for_keep(keep, 10)


def test_diversity_order_is_a_prefix_and_radius_matches_kcenter():
    batch = wavy_batch(n_episodes=12)
    plan = plan_coreset(batch, clean_report(12), strategy="diversity")
    assert sorted(plan.order.tolist()) == list(range(12))
    assert np.all(np.diff(plan.radius) <= 1e-12)  # coverage radius never grows with k
    for k in (1, 4, 9):
        selection = plan.selection(k)
        np.testing.assert_array_equal(selection.selected, plan.order[:k])
        assert plan.radius[k - 1] == pytest.approx(
            kcenter_radius(plan.features.matrix, selection.selected)
        )
        assert selection.nearest_selected_distance.max(initial=0) == pytest.approx(
            plan.radius[k - 1]
        )


def test_calibra_rejects_fail_but_keeps_benign_warn():
    batch = wavy_batch(n_episodes=8)
    plan = plan_coreset(batch, clean_report(8, p2="FAIL", p5="WARN"), strategy="calibra")
    assert plan.filtered == {2: "FAIL: frozen_block (faults.frozen_rate)"}
    assert 2 not in plan.order and 5 in plan.order and plan.order.size == 7
    selection = plan.selection(1.0)
    assert selection.n_requested == 8 and selection.selected.size == 7  # capped at eligible
    assert selection.not_selected.size == 0


def test_non_finite_episode_is_rejected_by_every_strategy():
    batch = wavy_batch(n_episodes=8)
    action = batch.action.copy()
    action[batch.offsets[4] + 3, 0] = np.inf
    dirty = make_batch([action[batch.episode_rows(i)] for i in range(8)])
    for strategy in ("diversity", "random", "herding", "calibra"):
        plan = plan_coreset(dirty, clean_report(8), strategy=strategy)
        assert list(plan.filtered) == [4], strategy
        assert plan.filtered[4].startswith("non-finite features")
        assert 4 not in plan.order
        assert np.isfinite(plan.selection(0.5).nearest_selected_distance).all()


def test_everything_filtered_suggests_diversity():
    batch = wavy_batch(n_episodes=3)
    with pytest.raises(OptionError, match=r"all 3 episodes were rejected.*--strategy diversity"):
        plan_coreset(batch, clean_report(3, p0="FAIL", p1="FAIL", p2="FAIL"), strategy="calibra")


def test_auto_rule_reasons():
    batch = wavy_batch(n_episodes=10)
    all_bad = clean_report(10, **{f"p{i}": "FAIL" for i in range(10)})
    plan = plan_coreset(batch, all_bad, strategy="auto", keep=0.3)
    assert plan.strategy == "diversity" and "every episode fails" in plan.strategy_reason
    some_bad = clean_report(10, p0="FAIL", p1="FAIL", p2="FAIL", p3="FAIL")
    plan = plan_coreset(batch, some_bad, strategy="auto", keep=0.3)
    assert plan.strategy == "calibra" and "budget (3) fits in the 6" in plan.strategy_reason
    plan = plan_coreset(batch, some_bad, strategy="auto", keep=8)
    assert "exceeds the 6" in plan.strategy_reason and "capped at 6" in plan.strategy_reason
    assert plan.selection(8).selected.size == 6


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_orders_distinct_eligible_episodes(strategy):
    batch = wavy_batch(n_episodes=9)
    plan = plan_coreset(batch, clean_report(9, p7="FAIL"), strategy=strategy, keep=0.5)
    filtering = plan.strategy in ("calibra", "quality", "influence")
    assert sorted(plan.order.tolist()) == [p for p in range(9) if not (filtering and p == 7)]
    assert np.isnan(plan.radius).all() != (plan.strategy in ("calibra", "diversity", "kcenter"))


def test_seed_none_is_deterministic_and_a_seed_moves_the_start_reproducibly():
    batch = wavy_batch(n_episodes=10)
    report = clean_report(10)
    a = plan_coreset(batch, report, strategy="diversity")
    b = plan_coreset(batch, report, strategy="diversity")
    np.testing.assert_array_equal(a.order, b.order)
    central = np.nanargmin(((a.features.matrix - a.features.matrix.mean(0)) ** 2).sum(1))
    assert a.order[0] == central
    s1 = plan_coreset(batch, report, strategy="diversity", seed=3)
    s2 = plan_coreset(batch, report, strategy="diversity", seed=3)
    np.testing.assert_array_equal(s1.order, s2.order)
    assert s1.order[0] == np.random.default_rng(3).integers(10)


def test_max_rank_truncates_the_order():
    plan = plan_coreset(wavy_batch(n_episodes=10), clean_report(10), strategy="herding", max_rank=3)
    assert plan.order.size == 3
    assert plan.selection(3).selected.size == 3
    with pytest.raises(OptionError, match="ranks only the first 3"):
        plan.selection(4)


def test_unknown_strategy_and_method():
    batch = wavy_batch(n_episodes=3)
    with pytest.raises(OptionError, match="unknown strategy 'best'"):
        plan_coreset(batch, clean_report(3), strategy="best")
    with pytest.raises(OptionError, match="method"):
        plan_coreset(batch, clean_report(3), method="fast")


def test_weighted_farthest_point_with_equal_weights_is_the_greedy_permutation():
    # STYLE golden: farthest-point sampling on 0..10 from 0 picks 10, then 5
    line = np.arange(11, dtype=np.float64)[:, None]
    order = weighted_farthest_point_order(line, np.ones(11), n_select=3, start=0)
    assert order.tolist() == [0, 10, 5]
    rng = np.random.default_rng(1)
    points = rng.normal(size=(40, 3))
    np.testing.assert_array_equal(
        weighted_farthest_point_order(points, np.ones(40), n_select=15, start=4),
        greedy_permutation(points, start=4, n_select=15).order,
    )


def test_weights_bias_the_next_pick():
    # from 0: plain pick is 10 (distance 10); weight 3 on point 4 (3·4 = 12 > 10) wins
    line = np.arange(11, dtype=np.float64)[:, None]
    weights = np.ones(11)
    weights[4] = 3.0
    order = weighted_farthest_point_order(line, weights, n_select=2, start=0)
    assert order.tolist() == [0, 4]


def test_summary_counts_reasons_and_compares_with_random():
    batch = wavy_batch(n_episodes=12)
    plan = plan_coreset(batch, clean_report(12, p3="FAIL"), strategy="calibra")
    selection = plan.selection(4)
    summary = coreset_summary(plan, selection)
    assert summary.rejected_by_reason == {"not selected": 7, "filtered: frozen_block": 1}
    assert (summary.n_selected, summary.n_filtered, summary.n_not_selected) == (4, 1, 7)
    assert summary.kcenter_radius == pytest.approx(plan.radius[3])
    assert summary.coverage_vs_random == pytest.approx(
        summary.coverage_mean_distance / summary.random_coverage_mean_distance
    )
    assert reason_kinds("FAIL: a (x); WARN: b (y)") == ["a", "b"]
