"""The episode table (sort, filter, pages, colours) and manual marks in the panel."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.coreset.marks import Marks
from calibra_engine.reports import DiagnosticReport, EpisodeResult, Flag
from inspector.marks_state import MarksStore
from inspector.table import EpisodeTable


def small_report() -> DiagnosticReport:
    """5 episodes (indices 10..14); 11 FAIL on jerk spikes, 13 WARN on idle; novelty varies."""
    flags = {
        11: (Flag("jerk_spikes", 11, "FAIL", 0.05, 0.02, "smoothness.jerk_spike_rate", "m"),),
        13: (Flag("idle", 13, "WARN", 0.4, 0.3, "task.idle_rate", "m"),),
    }
    episodes = [
        EpisodeResult(i, 40 + i, {11: "FAIL", 13: "WARN"}.get(i, "PASS"), flags.get(i, ()))
        for i in range(10, 15)
    ]
    per_episode = {
        "novelty": np.array([0.3, np.nan, 0.1, 0.5, 0.2]),
        "jerk_spike_rate": np.array([0.0, 0.05, 0.0, 0.01, 0.0]),
        "idle_rate": np.array([0.0, 0.0, 0.0, 0.4, 0.1]),
    }
    return DiagnosticReport(dataset={}, metrics={}, episodes=episodes, per_episode=per_episode)


def test_sort_filter_and_pages():
    table = EpisodeTable(small_report(), page_size=2)
    assert table.n_pages == 3 and table.page_positions().tolist() == [0, 1]
    table.set_sort("novelty", descending=True)  # NaN last either way
    assert table._visible.tolist() == [3, 0, 4, 2, 1]
    table.set_sort("novelty", descending=False)
    assert table._visible.tolist() == [2, 4, 0, 3, 1]
    table.set_sort("verdict", descending=True)  # FAIL, WARN, then PASS by position
    assert table._visible.tolist() == [1, 3, 0, 2, 4]
    table.set_filter("flagged")
    assert table._visible.tolist() == [1, 3] and table.n_pages == 1
    table.set_filter("flag: idle")
    assert table._visible.tolist() == [3]
    table.set_filter("all")
    table.set_page(7)
    assert table.page == 2 and table.page_positions().tolist() == [4]
    assert table.page_of(3) == 0
    with pytest.raises(KeyError):
        table.set_sort("nope", descending=False)


def test_cells_are_coloured_by_the_audits_threshold_decisions():
    table = EpisodeTable(small_report())
    np.testing.assert_array_equal(table.severity("jerk_spike_rate"), [0, 2, 0, 0, 0])
    np.testing.assert_array_equal(table.severity("idle_rate"), [0, 0, 0, 1, 0])
    page = table.html(current=1)
    row_11 = page.split("<tr data-episode='11'")[1].split("</tr>")[0]
    assert "outline" in row_11 and "background:#f8c9c4'>0.05<" in row_11  # FAIL cell red
    row_13 = page.split("<tr data-episode='13'")[1].split("</tr>")[0]
    assert "background:#fde9c4'>0.4<" in row_13  # WARN cell amber
    assert "background" not in page.split("<tr data-episode='12'")[1].split("</tr>")[0]


def test_marks_sort_and_filter():
    table = EpisodeTable(small_report())
    table.set_marks(np.array([0, 2, 0, 1, 0], np.int8))
    table.set_filter("marked")
    assert table._visible.tolist() == [1, 3]
    table.set_sort("mark", descending=True)
    assert table._visible.tolist() == [1, 3]
    assert "<td>drop</td>" in table.html()


def test_marks_store_leaves_out_unknown_episodes(tmp_path):
    store = MarksStore(tmp_path / "ds", home=tmp_path / "home")
    store.save(Marks(frozenset({1, 99}), frozenset({2})))
    marks, note = store.load(np.arange(10))
    assert marks == Marks(frozenset({1}), frozenset({2}))
    assert note == "1 saved marks name episodes this dataset lacks; left out"
    assert not (tmp_path / "ds").exists()  # never written into the dataset
    store.path.write_text("{not json")
    assert store.load(np.arange(3))[1].startswith("ignored the saved marks")
