"""Panel logic without a browser: set handle values server-side, check state and what was logged."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import viser

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.coreset.marks import Marks
from calibra_engine.coreset.plan import plan_coreset
from calibra_engine.formats.lerobot.write import write_lerobot_v3
from inspector.classes import FILTERED, SELECTED
from inspector.controller import Inspector
from inspector.ports import free_port
from inspector.recent import RecentDatasets
from tests.inspector import chunks_of, drain, rows_of, trace_chunks

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"


class MemoryRecordings:
    """A make_recording factory that keeps each recording's memory sink."""

    def __init__(self) -> None:
        self.memories: list = []
        self.recordings: list = []

    def __call__(self) -> rr.RecordingStream:
        rec = rr.RecordingStream("calibra_test", recording_id=str(uuid.uuid4()))
        self.memories.append(rec.memory_recording())
        self.recordings.append(rec)
        return rec

    def chunks(self, path: Path):
        self.recordings[-1].flush()
        return drain(self.memories[-1], path)


@pytest.fixture
def inspector(tmp_path, monkeypatch):
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    recordings = MemoryRecordings()
    app = Inspector(
        server,
        make_recording=recordings,
        planner=plan_coreset,
        recent=RecentDatasets(tmp_path / "recent.json"),
        export_dir=str(tmp_path),
    )
    app.recordings = recordings
    yield app
    app.close()
    for rec in recordings.recordings:
        rec.disconnect()
    server.stop()


@pytest.fixture
def demo_inspector(inspector):
    inspector.open(str(DEMO)).result(timeout=30)
    return inspector


def test_open_fills_summary_selection_and_episode(demo_inspector, tmp_path):
    from inspector.draw import first_flagged

    panel, session = demo_inspector.panel, demo_inspector.session
    counts = session.report.verdict_counts()  # read from the audit, not pinned
    assert panel.gui_summary.content.startswith(
        f"**60 episodes** · PASS {counts['PASS']} · WARN {counts['WARN']} · FAIL {counts['FAIL']}"
    )
    # default retention 30 % of 60 = 18
    n_filtered = len(session.plan.filtered)
    assert panel.gui_selection.content.startswith(
        f"**Selected 18 of 60** · rejected by filter {n_filtered}"
    )
    assert panel.gui_keep.value == "18"
    # the first FAIL episode is shown first
    first = session.report.episodes[first_flagged(session)]
    assert first.verdict == "FAIL" and panel.gui_episode.value == first.episode_index
    assert panel.gui_episode_info.content.startswith(
        f"**Episode {first.episode_index}: FAIL** ({first.length} steps)"
    )
    assert panel.gui_recent.options == (str(DEMO.resolve()),)
    chunks = demo_inspector.recordings.chunks(tmp_path / "open.rrd")
    paths = {p for p, _ in chunks}
    shown = f"/episodes/{first.episode_index}/action/arm"
    assert {"/embedding/pca_2d", "/overview/points", "/log", shown} <= paths


def test_slider_resends_class_ids_of_the_prefix(demo_inspector, tmp_path):
    demo_inspector.recordings.chunks(tmp_path / "before.rrd")  # drop what opening logged
    panel = demo_inspector.panel
    panel.gui_retention.value = 50  # server-side set fires the callback
    assert panel.gui_selection.content.startswith("**Selected 30 of 60**")
    assert panel.gui_keep.value == "30"
    chunks = demo_inspector.recordings.chunks(tmp_path / "slider.rrd")
    class_ids = rows_of(chunks, "/embedding/pca_2d", "Points2D:class_ids")
    assert len(class_ids) == 1
    plan = demo_inspector.session.plan
    np.testing.assert_array_equal(
        np.flatnonzero(class_ids[0] == SELECTED), np.sort(plan.order[:30])
    )
    assert not chunks_of(chunks, "/embedding/pca_2d", "Points2D:positions")


def test_keep_field_accepts_fraction_and_count_and_rejects_text(demo_inspector):
    panel = demo_inspector.panel
    panel.gui_keep.value = "0.1"  # 0.1 × 60 = 6 episodes → slider 10 %
    assert panel.gui_retention.value == 10
    assert panel.gui_selection.content.startswith("**Selected 6 of 60**")
    panel.gui_keep.value = "45"  # only 50 are eligible; 45 fit
    assert panel.gui_retention.value == 75
    assert panel.gui_selection.content.startswith("**Selected 45 of 60**")
    panel.gui_keep.value = "lots"
    assert "keep must be a fraction in (0, 1] or an episode count; found 'lots'" in (
        panel.gui_status.content
    )
    assert demo_inspector.session.n_keep == 45


def test_episode_picker_logs_that_episode_once(demo_inspector, tmp_path):
    panel = demo_inspector.panel
    demo_inspector.recordings.chunks(tmp_path / "before.rrd")
    panel.gui_episode.value = 25
    assert panel.gui_episode_info.content.startswith("**Episode 25: FAIL** (156 steps)")
    assert "frozen_block" in panel.gui_episode_info.content
    panel.gui_episode.value = 7
    panel.gui_episode.value = 25
    chunks = demo_inspector.recordings.chunks(tmp_path / "pick.rrd")
    groups = trace_chunks(chunks, "/episodes/25", "action")  # arm (6 joints) and gripper
    # logged once, re-shown by blueprint only
    assert {g: a.size for g, a in groups.items()} == {"arm": 156 * 6, "gripper": 156}
    panel.gui_episode.value = 999
    assert "no episode 999" in panel.gui_status.content


def test_colour_by_metric_logs_explicit_colours_and_back_clears_them(demo_inspector, tmp_path):
    panel = demo_inspector.panel
    demo_inspector.recordings.chunks(tmp_path / "before.rrd")
    assert "jerk_spike_rate" in panel.gui_colour_by.options
    panel.gui_colour_by.value = "verdict"
    panel.gui_colour_by.value = "selected / rejected"
    chunks = demo_inspector.recordings.chunks(tmp_path / "colour.rrd")
    colours = rows_of(chunks, "/embedding/pca_2d", "Points2D:colors")
    assert [c.size for c in colours] == [60, 0]  # verdict colours, then cleared
    # 0xD22D2DFF: FAIL red (210, 45, 45) as packed RGBA, episode 7 is a FAIL
    assert int(colours[0][7]) == 0xD22D2DFF


def test_policy_dropdown_updates_predicted_score(demo_inspector):
    panel = demo_inspector.panel
    panel.gui_policy.value = "diffusion"
    demo_inspector.update_prediction().result(timeout=20)
    assert panel.gui_prediction.content.startswith("**Predicted score (diffusion): ")
    assert "`faults.frozen_rate`" in panel.gui_prediction.content


def test_scene_click_picks_the_nearest_episode(demo_inspector):
    cloud = demo_inspector.cloud
    target = cloud.points[31]
    origin = (float(target[0]), float(target[1]), float(target[2]) + 10.0)
    assert cloud.pick(origin, (0.0, 0.0, -1.0)) == 31


def test_bad_path_shows_error_and_keeps_the_session(demo_inspector, tmp_path):
    missing = tmp_path / "nope"
    demo_inspector.open(str(missing)).result(timeout=10)
    assert demo_inspector.panel.gui_status.content.startswith("**Error:**")
    assert "nope" in demo_inspector.panel.gui_status.content
    assert demo_inspector.session.path == str(DEMO)
    demo_inspector.panel.gui_retention.value = 20  # still responsive
    assert demo_inspector.panel.gui_selection.content.startswith("**Selected 12 of 60**")


def _write(tmp_path: Path, lengths: list[int], *, with_state: bool) -> Path:
    rng = np.random.default_rng(0)
    n = sum(lengths)
    action = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0).astype(np.float32)
    batch = EpisodeBatch(
        action=action,
        state=action[:, :2].copy() if with_state else None,
        timestamp_s=np.concatenate([np.arange(k) / 30.0 for k in lengths]),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(lengths)),
        fps_hz=30.0,
        action_names=("x", "y", "z"),
    )
    out = tmp_path / f"ds_{len(lengths)}_{with_state}"
    write_lerobot_v3(batch, out, tasks=["t"], robot_type="test")
    return out


def test_dataset_without_state_and_one_episode_still_opens(inspector, tmp_path):
    path = _write(tmp_path, [90], with_state=False)
    inspector.open(str(path)).result(timeout=30)
    assert inspector.session.n_episodes == 1
    assert inspector.panel.gui_summary.content.startswith("**1 episodes**")
    assert inspector._notes[0]["state"].startswith("This dataset has no state channel")
    chunks = inspector.recordings.chunks(tmp_path / "one.rrd")
    texts = {p: chunks_of(chunks, p, "TextDocument:text") for p in ("/notes/state",)}
    assert texts["/notes/state"][0][0].startswith("This dataset has no state channel")


def test_exports_select_exactly_what_calibra_prune_selects(demo_inspector, tmp_path, capsys):
    import json

    from calibra_engine.cli import main

    panel = demo_inspector.panel
    panel.gui_keep.value = "0.25"  # 0.25 × 60 = 15
    demo_inspector.export_coreset(str(tmp_path / "c.json")).result(timeout=60)
    exported = json.loads((tmp_path / "c.json").read_text())
    assert exported["keep"] == 0.25 and exported["n_requested"] == 15
    capsys.readouterr()
    assert main(["prune", str(DEMO), "--keep", "0.25", "--json"]) == 0
    pruned = json.loads(capsys.readouterr().out)
    assert exported["selected"] == pruned["selected"]
    assert exported["rejected"] == pruned["rejected"]
    demo_inspector.export_dataset(str(tmp_path / "out")).result(timeout=120)
    note = json.loads((tmp_path / "out" / "calibra_export.json").read_text())
    assert note["source_episode_index"] == sorted(pruned["selected"])


def test_table_choice_shows_that_episode(demo_inspector):
    panel, report = demo_inspector.table_panel, demo_inspector.session.report
    panel.gui_sort.value = "jerk_spike_rate"
    panel.gui_descending.value = True
    labels = panel.gui_row.options
    top = int(np.nanargmax(report.per_episode["jerk_spike_rate"]))  # most spikes first
    expected = f"{report.episodes[top].episode_index} · {report.episodes[top].verdict}"
    assert labels[0] == "(choose a row)" and labels[1] == expected
    panel.gui_row.value = labels[1]
    assert demo_inspector.episode_position == top
    assert demo_inspector.panel.gui_episode.value == report.episodes[top].episode_index
    assert f"data-episode='{report.episodes[top].episode_index}' style='outline" in (
        panel.gui_table.content
    )
    panel.gui_filter.value = "PASS"
    assert all(label.endswith("PASS") for label in panel.gui_row.options[1:])
    n_pass = report.verdict_counts()["PASS"]
    assert f"{n_pass} of 60 episodes · page 1 of {-(-n_pass // 15)}" in panel.gui_table.content


def test_marks_change_the_selection_persist_and_reload(demo_inspector, tmp_path):
    app = demo_inspector
    app.show_episode(7)  # a FAIL episode of the demo (as the filter rejects it or not)
    app.mark_shown("keep")
    assert app.session.marks == Marks(keep=frozenset({7}))
    assert app.session.class_ids()[7] == SELECTED
    assert "by hand: keep 1, drop 0" in app.panel.gui_selection.content
    assert "**Selected 18 of 60**" in app.panel.gui_selection.content  # keep counts in budget
    kept_first = int(app.session.plan.order[0])
    app.show_episode(kept_first)
    app.recordings.chunks(tmp_path / "before.rrd")  # drop what was logged so far
    app.mark_shown("drop")
    assert app.session.class_ids()[kept_first] == FILTERED
    saved = json.loads(app.marks_store.path.read_text())
    assert (saved["keep"], saved["drop"]) == ([7], [kept_first])
    assert str(tmp_path) in str(app.marks_store.path) and DEMO.name in app.marks_store.path.name
    chunks = app.recordings.chunks(tmp_path / "marks.rrd")
    (class_ids,) = rows_of(chunks, "/embedding/pca_2d", "Points2D:class_ids")
    assert class_ids[7] == SELECTED and class_ids[kept_first] == FILTERED
    # the exported list honours them: forced keep first, forced drop rejected as manual
    app.export_coreset(str(tmp_path / "c.json")).result(timeout=60)
    document = json.loads((tmp_path / "c.json").read_text())
    assert document["selected"][0] == 7 and len(document["selected"]) == 18
    manual = [r for r in document["rejected"] if r["reason"] == "manual"]
    assert [r["episode_index"] for r in manual] == [kept_first]
    # reopening the dataset reloads the marks
    app.open(str(DEMO)).result(timeout=60)
    assert app.session.marks == Marks(frozenset({7}), frozenset({kept_first}))
    assert "<td>keep</td>" in app.table.html() or app.table.marks[7] == 1


def test_views_folder_legend_groups_and_unplaced(demo_inspector, monkeypatch):
    from inspector import draw

    views = demo_inspector.views_panel
    entries = draw.legend_entries(demo_inspector.session, "selected / rejected")
    assert entries[0] == ("colour = selection", None)
    legend = views.gui_legend.content
    assert all(str(label) in legend for label, _ in entries)
    demo_inspector.panel.gui_colour_by.value = "verdict"
    assert "colour = verdict" in views.gui_legend.content
    slugs = list(views._boxes)
    assert views.shown_groups() is None and slugs
    shown = []
    real = draw.draw_episode
    monkeypatch.setattr(
        draw, "draw_episode", lambda *a, **k: shown.append(k["shown_groups"]) or real(*a, **k)
    )
    views._boxes[slugs[0]].value = False  # untick the first group: the blueprint follows
    assert shown[-1] == slugs[1:]
    pca_2d = demo_inspector.session.embedding()[0]
    for position in np.flatnonzero(~np.isfinite(pca_2d).all(axis=1)):  # the NaN-action episode
        assert f"episode {demo_inspector.session.report.episodes[position].episode_index} ·" in (
            views.gui_unplaced.content
        )
