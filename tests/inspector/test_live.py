"""Live mode (``calibra inspect --watch``): a simulated recording session read back from Rerun."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest
import rerun as rr
import viser

from calibra_engine.cli import main
from calibra_engine.watch import Watcher, WatchOptions
from inspector import live
from inspector.classes import VERDICT_CLASS_IDS
from inspector.controller import Inspector
from inspector.live import LiveFeed, LiveView, start_live
from inspector.live_state import align_signs
from inspector.ports import free_port
from inspector.recent import RecentDatasets
from tests.formats.lerobot_fixtures import write_lerobot_v21
from tests.inspector import chunks_of, drain, rows_of, trace_chunks
from tests.watch.session import FPS, FakeClock, faulty_episode, smooth_episode, write_v21_episode

# verdicts of this session (as in tests/watch/test_watcher.py): an injected frozen block is a
# FAIL ("the action stream froze"), injected jerk spikes a WARN ("move more smoothly")
FAULTS = {3: "frozen_block", 4: "jerk_spikes"}
PASS_ID, WARN_ID, FAIL_ID = (int(VERDICT_CLASS_IDS[i]) for i in (1, 2, 0))


def _episode(index):
    if index in FAULTS:
        return faulty_episode(FAULTS[index], seed=index)
    return smooth_episode(index), None


@pytest.fixture
def memory_rec():
    rec = rr.RecordingStream("calibra_test", recording_id=str(uuid.uuid4()))
    memory = rec.memory_recording()
    yield rec, memory
    rec.disconnect()


@pytest.fixture
def shown(monkeypatch):
    """Episode index of every blueprint live mode sends (it still builds the real one)."""
    indexes = []
    real = live.inspector_blueprint

    def spy(*, episode_index, **kwargs):
        indexes.append(episode_index)
        return real(episode_index=episode_index, **kwargs)

    monkeypatch.setattr(live, "inspector_blueprint", spy)
    return indexes


def test_each_saved_episode_gains_a_point_a_log_line_and_the_trace_view(
    tmp_path, memory_rec, shown
):
    rec, memory = memory_rec
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(0)], fps=FPS)
    clock = FakeClock()
    watcher = Watcher(root, options=WatchOptions(debounce_s=0.3), clock=clock)
    feed = LiveFeed(watcher, LiveView(rec, root=str(root)))
    feed.view.start()
    for index in range(6):
        if index:
            write_v21_episode(root, index, *_episode(index))
        assert watcher.step() == []  # not stable yet
        clock.advance(0.31)
        assert [s.episode_index for s in watcher.step()] == [index]
        snapshot = feed.render_pending()
        assert snapshot.new_positions.tolist() == [index]
    assert feed.render_pending() is None  # nothing new: nothing logged
    chunks = drain(memory, tmp_path / "live.rrd")

    sizes = [p.size // 2 for p in rows_of(chunks, "/embedding/pca_2d", "Points2D:positions")]
    assert sizes == [1, 2, 3, 4, 5, 6]  # one log call per episode, one more point each time
    assert rows_of(chunks, "/embedding/pca_3d", "Points3D:positions")[-1].size == 6 * 3
    class_ids = rows_of(chunks, "/embedding/pca_2d", "Points2D:class_ids")[-1]
    assert class_ids.tolist() == [PASS_ID, PASS_ID, PASS_ID, FAIL_ID, WARN_ID, PASS_ID]
    texts = np.concatenate(chunks_of(chunks, "/log", "TextLog:text")).tolist()
    assert [t.split(" — ")[0] for t in texts] == [
        "episode 0 PASS", "episode 1 PASS", "episode 2 PASS",
        "episode 3 FAIL", "episode 4 WARN", "episode 5 PASS",
    ]  # fmt: skip
    assert "frozen_block" in texts[3] and "jerk_spikes" in texts[4]
    levels = np.concatenate(chunks_of(chunks, "/log", "TextLog:level")).tolist()
    assert levels[3:5] == ["ERROR", "WARN"]
    action = trace_chunks(chunks, "/episodes/5", "action")
    assert sum(a.size for a in action.values()) == 300 * 6  # newest episode: 300 steps × 6 dims
    bands = [p for p, _ in chunks if p.startswith("/episodes/3/action/")]
    assert any(p.endswith("/flag/frozen_block") for p in bands)  # its range drawn on the trace
    assert shown == [None, 0, 1, 2, 3, 4, 5]  # waiting view, then always the newest episode
    overview = rows_of(chunks, "/overview/points", "Points2D:class_ids")[-1]
    assert overview.tolist() == class_ids.tolist()


def test_background_threads_batch_the_initial_scan_and_stop_cleanly(tmp_path, memory_rec, shown):
    rec, memory = memory_rec
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(i) for i in range(3)], fps=FPS)
    options = WatchOptions(debounce_s=0.05, poll_interval_s=0.2)
    feed = LiveFeed(Watcher(root, options=options), LiveView(rec, root=str(root)))
    feed.start()
    try:
        assert feed.wait_for(3, timeout_s=10)
        for index in (3, 4):  # saved while the inspector runs
            write_v21_episode(root, index, *_episode(index))
            assert feed.wait_for(index + 1, timeout_s=10)
    finally:
        started = time.monotonic()
        feed.stop()
    # stop returns promptly: it wakes the watch loop and the renderer instead of waiting
    assert time.monotonic() - started < 0.5
    assert not feed.is_running and feed.error is None
    chunks = drain(memory, tmp_path / "threads.rrd")
    assert rows_of(chunks, "/embedding/pca_2d", "Points2D:positions")[-1].size == 5 * 2
    texts = np.concatenate(chunks_of(chunks, "/log", "TextLog:text")).tolist()
    assert sorted(t.split(" — ")[0] for t in texts) == [
        "episode 0 PASS", "episode 1 PASS", "episode 2 PASS", "episode 3 FAIL", "episode 4 WARN"
    ]  # fmt: skip
    assert shown[-1] == 4


def test_episodes_arriving_together_are_one_render(tmp_path, memory_rec, shown):
    rec, memory = memory_rec
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(i) for i in range(3)], fps=FPS)
    clock = FakeClock()
    watcher = Watcher(root, options=WatchOptions(debounce_s=0.3), clock=clock)
    feed = LiveFeed(watcher, LiveView(rec, root=str(root)))
    watcher.step()
    clock.advance(0.31)
    assert len(watcher.step()) == 3  # the initial scan of a directory
    assert feed.render_pending().new_positions.tolist() == [0, 1, 2]
    chunks = drain(memory, tmp_path / "batch.rrd")
    assert len(rows_of(chunks, "/embedding/pca_2d", "Points2D:positions")) == 1
    texts = np.concatenate(chunks_of(chunks, "/log", "TextLog:text")).tolist()
    assert texts == ["episode 0 PASS", "episode 1 PASS", "episode 2 PASS"]
    assert {p.split("/")[2] for p, _ in chunks if p.startswith("/episodes/")} == {"2"}
    assert shown == [2]


def test_panel_shows_a_live_counter_and_the_newest_episode(tmp_path, monkeypatch):
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    recordings, memories = [], []

    def make_recording():
        recordings.append(rr.RecordingStream("calibra_test", recording_id=str(uuid.uuid4())))
        memories.append(recordings[-1].memory_recording())
        return recordings[-1]

    inspector = Inspector(
        server, make_recording=make_recording, planner=None,
        recent=RecentDatasets(tmp_path / "recent.json"),
    )  # fmt: skip
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(0), smooth_episode(1)], fps=FPS)
    feed = start_live(inspector, Watcher(root, options=WatchOptions(debounce_s=0.05)))
    try:
        assert feed.wait_for(2, timeout_s=10)
        write_v21_episode(root, 3, *_episode(3))
        assert feed.wait_for(3, timeout_s=10)
        panel = inspector.panel
        assert "**3 episodes** · PASS 2 · WARN 0 · FAIL 1" in panel.gui_summary.content
        assert "Newest: episode 3 **FAIL**" in panel.gui_summary.content
        assert panel.gui_status.content.startswith("`ep 3 ")  # the watcher's operator line
        assert "FAIL  RE-RECORD: the action stream froze" in panel.gui_status.content
        assert panel.gui_episode.value == 3
        assert inspector.cloud.points.shape == (3, 3)
        assert panel.gui_strategy.disabled and panel.gui_open.disabled
        inspector.show_episode_index(1)  # picking an older episode logs its traces on demand
        assert inspector.episode_position == 1
        recordings[0].flush()
        chunks = drain(memories[0], tmp_path / "panel.rrd")
    finally:
        feed.stop()
        inspector.close()
        for rec in recordings:
            rec.disconnect()
        server.stop()
    assert len(recordings) == 1  # one recording for the whole session
    assert rows_of(chunks, "/embedding/pca_2d", "Points2D:positions")[-1].size == 3 * 2
    assert any(p.startswith("/episodes/1/action") for p, _ in chunks)  # picked: logged


def test_align_signs_flips_only_disagreeing_components():
    previous = np.array([[1.0, 2.0], [3.0, -1.0]])
    # column 0 agrees (1·1 + 3·3 > 0); column 1 is the negated previous plus a new row
    scores = np.array([[1.0, -2.0], [3.0, 1.0], [np.nan, 5.0]])
    flipped = align_signs(scores, previous)
    np.testing.assert_array_equal(flipped[:2], [[1.0, 2.0], [3.0, -1.0]])
    assert flipped[2, 1] == -5.0
    assert align_signs(scores, None) is scores


def test_watch_of_a_missing_directory_exits_2(tmp_path, capsys):
    missing = tmp_path / "not_recorded_yet"
    assert main(["inspect", "--watch", str(missing), "--no-open"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("calibra: error: expected a directory to watch at ")
    assert f"{missing}; found nothing" in err


def test_watch_with_a_dataset_path_too_exits_2(tmp_path, capsys):
    assert main(["inspect", "data", "--watch", str(tmp_path)]) == 2
    assert "--watch DIR shows a directory being recorded; found PATH 'data'" in (
        capsys.readouterr().err
    )
