"""The one keep rule, manual marks, the strategy registry and the select_coreset call."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.coreset import strategies
from calibra_engine.coreset.api import select_coreset
from calibra_engine.coreset.keep import n_for_keep, parse_keep
from calibra_engine.coreset.marks import (
    MANUAL_REASON,
    Marks,
    load_marks,
    parse_episode_list,
    save_marks,
)
from calibra_engine.coreset.plan import plan_coreset
from calibra_engine.errors import OptionError
from tests.coreset.test_features import wavy_batch
from tests.coreset.test_plan import clean_report


@pytest.mark.parametrize(
    ("text", "value"), [("0.5", 0.5), ("1.0", 1.0), ("1", 1), ("30", 30), ("1e-1", 0.1)]
)
def test_parse_keep_reads_fractions_and_counts(text, value):
    parsed = parse_keep(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("text", ["x", "", "0.5.1", "nan", "inf"])
def test_parse_keep_rejects_what_is_not_a_number(text):
    with pytest.raises(OptionError, match="keep must be"):
        parse_keep(text)


def test_half_of_nine_is_five_everywhere():
    # issue #12: the CLI kept 5, the inspector 4 (banker's rounding of 4.5)
    assert n_for_keep(parse_keep("0.5"), 9) == 5
    assert n_for_keep(0.5, 9) == 5
    assert n_for_keep(parse_keep("9"), 9) == 9
    with pytest.raises(OptionError, match=r"count in \[1, 9\]"):
        n_for_keep(parse_keep("10"), 9)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 10_000), st.floats(1e-6, 1.0))
def test_fraction_rounds_half_up_within_one(n, fraction):
    k = n_for_keep(fraction, n)
    assert 1 <= k <= n
    assert abs(k - fraction * n) <= 0.5 + 1e-9 or k == 1


def test_episode_lists_and_ranges():
    assert parse_episode_list("3,5,10-12") == {3, 5, 10, 11, 12}
    assert parse_episode_list(" 7 , ,8-8") == {7, 8}
    for bad in ("a", "5-3", "1-x", "-2"):
        with pytest.raises(OptionError, match="--drop-episodes"):
            parse_episode_list(bad, option="--drop-episodes")


def test_marks_conflict_and_toggle():
    with pytest.raises(OptionError, match="both keep and drop: 2-3"):
        Marks(frozenset({1, 2, 3}), frozenset({2, 3}))
    marks = Marks().mark(4, "keep").mark(5, "drop")
    assert (marks.of(4), marks.of(5), marks.of(6)) == ("keep", "drop", None)
    assert marks.mark(4, "drop").to_dict() == {"keep": [], "drop": [4, 5]}
    assert not marks.mark(4, None).mark(5, None)


def test_marks_file_round_trip_and_bad_files(tmp_path):
    path = save_marks(Marks(frozenset({1}), frozenset({2, 3})), tmp_path / "m.json", dataset="d")
    assert json.loads(path.read_text()) == {"dataset": "d", "keep": [1], "drop": [2, 3]}
    assert load_marks(path) == Marks(frozenset({1}), frozenset({2, 3}))
    (tmp_path / "bad.json").write_text('{"keep": ["1"]}')
    with pytest.raises(OptionError, match="'keep' must be a list of episode numbers"):
        load_marks(tmp_path / "bad.json")
    with pytest.raises(OptionError, match="cannot read the marks file"):
        load_marks(tmp_path / "missing.json")


def test_forced_keep_counts_against_the_budget_and_drop_is_manual():
    batch = wavy_batch(n_episodes=10)
    report = clean_report(10, p2="FAIL")
    plan = plan_coreset(batch, report, strategy="calibra")
    plain = plan.selection(4)
    dropped = int(plain.selected[0])
    marks = Marks(frozenset({2}), frozenset({dropped}))  # keep a FAIL episode by hand
    selection = plan.selection(4, marks)
    assert selection.selected.size == 4 and selection.selected[0] == 2
    assert dropped not in selection.selected and selection.filtered[dropped] == MANUAL_REASON
    assert 2 not in selection.filtered  # the forced keep overrides the quality filter
    # the budget's other three are the order's first three unmarked episodes
    rest = [p for p in plan.order.tolist() if p not in (2, dropped)][:3]
    assert selection.selected[1:].tolist() == rest
    np.testing.assert_array_equal(selection.manual_keep, [2])
    np.testing.assert_array_equal(selection.manual_drop, [dropped])
    # more forced keeps than the budget: all kept, nothing else
    many = plan.selection(2, Marks(frozenset({0, 1, 3})))
    assert many.selected.tolist() == [0, 1, 3] and many.n_requested == 2


def test_marks_use_source_episode_numbers():
    batch = replace(wavy_batch(n_episodes=6), episode_index=np.arange(100, 106))
    plan = plan_coreset(batch, clean_report(6), strategy="diversity")
    selection = plan.selection(2, Marks(frozenset({104})))
    assert selection.selected[0] == 4
    with pytest.raises(
        OptionError, match=r"not in the dataset: 4 \(episode numbers run 100..105\)"
    ):
        plan.selection(2, Marks(frozenset({4})))


def test_select_coreset_writes_what_it_selected(tmp_path):
    batch = wavy_batch(n_episodes=9)
    report = clean_report(9, p7="FAIL")
    coreset = select_coreset(batch, report, keep=0.5, marks=Marks(drop=frozenset({0})))
    assert len(coreset.selected_episodes) == 5 and 0 not in coreset.selected_episodes
    document = coreset.document(dataset_path="/d")
    assert document["keep"] == 0.5 and document["n_requested"] == 5
    reasons = {r["episode_index"]: r["reason"] for r in document["rejected"]}
    assert reasons[0] == "manual" and reasons[7] == "filtered"
    assert coreset.summary.rejected_by_reason["manual"] == 1
    assert (coreset.summary.n_manual_drop, coreset.summary.n_filtered) == (1, 1)
    written = coreset.write_list(tmp_path / "c.json", dataset_path="/d")
    assert json.loads(written.read_text()) == json.loads(json.dumps(document))
    csv_rows = coreset.write_list(tmp_path / "c.csv", dataset_path="/d").read_text().splitlines()
    assert any(r.startswith("0,manual,,manual: dropped by hand") for r in csv_rows)
    # the inspector's path: the same call on a cached full plan selects the same episodes
    full = plan_coreset(batch, report, strategy="calibra")
    again = select_coreset(batch, report, keep=0.5, marks=coreset.marks, plan=full)
    assert again.selected_episodes == coreset.selected_episodes


def test_a_strategy_is_one_registry_entry():
    def reverse(data):
        order = np.arange(len(data.rows))[::-1][: data.n_select]
        return order, np.full(data.n_select, np.nan)

    strategies.register(strategies.Strategy("reverse", "last episode first", False, reverse))
    try:
        plan = plan_coreset(wavy_batch(n_episodes=5), clean_report(5), strategy="reverse")
        assert plan.order.tolist() == [4, 3, 2, 1, 0]
        assert plan.strategy_reason == "last episode first"
        with pytest.raises(ValueError, match="registered already"):
            strategies.register(strategies.Strategy("reverse", "", False, reverse))
    finally:
        del strategies.REGISTRY["reverse"]


def test_registry_sets_match_the_documented_strategies():
    assert strategies.STRATEGIES[-1] == "auto" and len(strategies.STRATEGIES) == 9
    assert sorted(strategies.FILTERING_STRATEGIES) == ["calibra", "influence", "quality"]
    assert sorted(strategies.DIVERSITY_STRATEGIES) == ["calibra", "diversity", "kcenter"]
