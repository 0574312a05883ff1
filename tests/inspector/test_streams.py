"""What the inspector logs to Rerun, read back from an .rrd with rerun.chunk.RrdReader."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.coreset.plan import plan_coreset
from inspector import streams
from inspector.classes import FILTERED, SELECTED
from inspector.session import open_session
from tests.inspector import chunks_of, column, drain, trace_chunks

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"


@pytest.fixture(scope="module")
def demo():
    return open_session(DEMO, planner=plan_coreset)


@pytest.fixture
def recording():
    rec = rr.RecordingStream("calibra_test", recording_id=str(uuid.uuid4()))
    memory = rec.memory_recording()
    yield rec, memory
    rec.disconnect()


def test_embedding_has_one_point_per_episode_and_selection_class_ids(demo, recording, tmp_path):
    rec, memory = recording
    pca_2d, pca_3d = demo.embedding()
    demo.n_keep = 18  # 30 % of 60
    streams.log_annotations(rec)
    streams.log_embedding(rec, demo.report, pca_2d, pca_3d, demo.class_ids())
    chunks = drain(memory, tmp_path / "e.rrd")
    positions = chunks_of(chunks, "/embedding/pca_2d", "Points2D:positions")[0].reshape(-1, 2)
    assert positions.shape == (60, 2)
    np.testing.assert_allclose(positions, pca_2d.astype(np.float32), equal_nan=True)
    assert chunks_of(chunks, "/embedding/pca_3d", "Points3D:positions")[0].shape == (180,)
    class_ids = chunks_of(chunks, "/embedding/pca_2d", "Points2D:class_ids")[0]
    # selected = the first 18 of the plan's greedy order; filtered = the plan's rejections
    expected_selected = np.sort(demo.plan.order[:18])
    np.testing.assert_array_equal(np.flatnonzero(class_ids == SELECTED), expected_selected)
    np.testing.assert_array_equal(
        np.flatnonzero(class_ids == FILTERED), np.array(sorted(demo.plan.filtered))
    )
    labels = chunks_of(chunks, "/embedding/pca_2d", "Points2D:labels")[0]
    assert labels[7].startswith("episode 7 · FAIL")


def test_retention_change_resends_only_class_ids(demo, recording, tmp_path):
    rec, memory = recording
    demo.n_keep = 30
    streams.log_selection_classes(rec, demo.class_ids(), has_3d=True)
    chunks = [c for c in drain(memory, tmp_path / "s.rrd") if c[0].startswith("/embedding")]
    assert [path for path, _ in chunks] == ["/embedding/pca_2d", "/embedding/pca_3d"]
    for _, batch in chunks:
        components = [n for n in batch.schema.names if ":" in n]
        assert components in (["Points2D:class_ids"], ["Points3D:class_ids"])
    class_ids = chunks_of(chunks, "/embedding/pca_2d", "Points2D:class_ids")[0]
    # the plan ranks 50 eligible episodes, so 30 requested → 30 selected
    assert int((class_ids == SELECTED).sum()) == 30


def test_episode_traces_are_grouped_with_spikes_and_flag_bands_on_them(demo, recording, tmp_path):
    rec, memory = recording
    position = demo.batch.position_of(25)  # demo fault: frozen block at steps 92–128
    notes = streams.log_episode(rec, demo.batch, demo.report, position)
    chunks = drain(memory, tmp_path / "ep.rrd")
    n_steps = int(demo.batch.lengths[position])
    action = demo.batch.action[demo.batch.episode_rows(position)]
    assert notes == {}
    groups = trace_chunks(chunks, "/episodes/25", "action")
    # the demo's names: six *.pos joints and a gripper → two plots, every dimension once
    assert {g: v.size for g, v in groups.items()} == {"arm": n_steps * 6, "gripper": n_steps}
    np.testing.assert_allclose(groups["arm"].reshape(n_steps, 6), action[:, :6], rtol=1e-6)
    names = chunks_of(chunks, "/episodes/25/action/arm", "SeriesLines:names")[0]
    assert list(names) == list(demo.batch.action_names[:6])
    steps = chunks_of(chunks, "/episodes/25/action/arm", "step")[0]
    np.testing.assert_array_equal(steps, np.arange(n_steps))
    # the jerk spike: one white × on the arm plot at step 128, on one of the arm's own lines
    spike = "/episodes/25/action/arm/jerk_spikes"
    np.testing.assert_array_equal(chunks_of(chunks, spike, "step")[0], [128])
    value = chunks_of(chunks, spike, "Scalars:scalars")[0][0]
    assert np.isclose(action[128, :6], value).any()
    assert list(chunks_of(chunks, spike, "SeriesPoints:names")[0]) == ["jerk spike"]
    assert chunks_of(chunks, spike, "SeriesPoints:marker_sizes")[0][0] >= 8
    # the frozen block: a band above the arm's lines over exactly its steps
    band = "/episodes/25/action/arm/flag/frozen_block"
    np.testing.assert_array_equal(chunks_of(chunks, band, "step")[0], np.arange(92, 128))
    level = chunks_of(chunks, band, "Scalars:scalars")[0]
    assert np.unique(level).size == 1 and level[0] > np.nanmax(action[:, :6])
    # one legend entry per flag kind on the plot, not one per joint
    legend = [
        str(n)
        for path, batch in chunks
        if path.startswith("/episodes/25/action/arm/")
        and "SeriesPoints:names" in batch.schema.names
        for n in column(batch, "SeriesPoints:names")
    ]
    assert sorted(legend) == ["frozen_block", "jerk spike", "velocity_discontinuity"]
    events = chunks_of(chunks, "/episodes/25/flag_events", "TextLog:text")[0]
    assert events[0].startswith("frozen_block steps 92–128: RE-RECORD")


def test_verdict_log_lists_every_flagged_episode(demo, recording, tmp_path):
    rec, memory = recording
    streams.log_verdict_log(rec, demo.report)
    texts = chunks_of(drain(memory, tmp_path / "log.rrd"), "/log", "TextLog:text")[0]
    # summary line + one line per flagged episode (counts read from the audit)
    counts = demo.report.verdict_counts()
    assert len(texts) == 1 + counts["WARN"] + counts["FAIL"]
    assert texts[0] == (
        f"60 episodes: PASS {counts['PASS']}, WARN {counts['WARN']}, FAIL {counts['FAIL']}"
    )


def test_overview_positions_are_unit_scaled_and_classed_by_verdict(demo, recording, tmp_path):
    rec, memory = recording
    streams.log_overview(rec, demo.report)
    chunks = drain(memory, tmp_path / "o.rrd")
    xy = chunks_of(chunks, "/overview/points", "Points2D:positions")[0].reshape(-1, 2)
    assert xy.shape == (60, 2)
    assert xy.min() == 0.0 and xy.max() == 1.0
    class_ids = chunks_of(chunks, "/overview/points", "Points2D:class_ids")[0]
    counts = demo.report.verdict_counts()
    expected = [counts["PASS"], counts["WARN"], counts["FAIL"]]  # class ids 10, 11, 12
    assert np.bincount(class_ids, minlength=13)[10:].tolist() == expected


def test_episode_without_state_or_flags_says_why(recording, tmp_path):
    rec, memory = recording
    batch = EpisodeBatch(
        action=np.zeros((10, 2), np.float32),
        state=None,
        timestamp_s=np.arange(10) / 10.0,
        offsets=offsets_from_lengths([10]),
        episode_index=np.array([4]),
    )
    from calibra_engine.reports import DiagnosticReport, EpisodeResult

    report = DiagnosticReport({}, {}, [EpisodeResult(4, 10, "PASS", ())])
    notes = streams.log_episode(rec, batch, report, 0)
    assert set(notes) == {"state"}
    assert "no state channel" in notes["state"]
    chunks = drain(memory, tmp_path / "n.rrd")
    assert {path for path, _ in chunks} >= {"/episodes/4/action/dims_0"}
    assert not any(path.startswith("/episodes/4/state") for path, _ in chunks)
