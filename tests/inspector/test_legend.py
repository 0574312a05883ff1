"""Colours that explain themselves: legends, palettes, opening bounds, NaN episodes, the pick."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from calibra_engine.coreset.plan import plan_coreset
from calibra_engine.formats import load_dataset
from inspector import draw, streams
from inspector.classes import SELECTION_CLASSES, VERDICT_CLASSES
from inspector.legend import legend_positions, metric_legend, unplaced_episodes, view_bounds
from inspector.panel import COLOUR_BY_FIXED
from inspector.scene import scene_points
from inspector.session import open_session
from layouts.inspector import OVERVIEW_BOUNDS
from tests.conftest import shared_dataset
from tests.inspector import blueprint_views, chunks_of, drain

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


def _inside(points, bounds) -> bool:
    (x0, x1), (y0, y1) = bounds
    points = points[np.isfinite(points).all(axis=1)]
    return bool(
        np.all((points[:, 0] >= x0) & (points[:, 0] <= x1))
        and np.all((points[:, 1] >= y0) & (points[:, 1] <= y1))
    )


def test_selection_and_verdict_palettes_are_far_apart():
    selection = np.array([rgb for _, _, rgb in SELECTION_CLASSES], float)
    verdict = np.array([rgb for _, _, rgb in VERDICT_CLASSES], float)
    distance = np.linalg.norm(selection[:, None] - verdict[None], axis=-1)
    # "selected" must not read as PASS (it was (30,160,80) vs (60,160,90): distance 32)
    assert distance.min() > 80


def test_every_2d_view_opens_on_all_its_points_and_its_legend(demo, tmp_path):
    pca_2d = demo.embedding()[0]
    bounds = view_bounds(pca_2d, draw.LEGEND_ROWS)
    assert _inside(pca_2d, bounds)
    assert _inside(legend_positions(pca_2d, draw.LEGEND_ROWS), bounds)
    overview = streams.overview_positions(demo.report)
    assert _inside(overview, OVERVIEW_BOUNDS)
    assert _inside(legend_positions(np.array([[0, 0], [1, 1.0]]), 6), OVERVIEW_BOUNDS)
    position = demo.batch.position_of(7)
    views = blueprint_views(draw.episode_blueprint(demo, position, {}), tmp_path / "b.rbl")
    opened = [v["bounds"] for v in views.values() if v.get("kind") == "2D" and "bounds" in v]
    assert len(opened) == 2  # the embedding and the overview, nothing left to auto-zoom
    assert _inside(pca_2d, views["PCA 2-D (legend on the right names the colouring)"]["bounds"])


def test_legend_names_the_active_colouring_with_counts(demo):
    demo.n_keep = 18
    selection = draw.legend_entries(demo, COLOUR_BY_FIXED[0])
    assert selection[0] == ("colour = selection", None)  # the title row, no swatch
    counts = demo.counts()
    assert selection[1][0] == f"selected ({counts['selected']})"
    verdict = draw.legend_entries(demo, COLOUR_BY_FIXED[1])
    n = demo.report.verdict_counts()  # read from the audit, not pinned
    assert [label for label, _ in verdict] == [
        "colour = verdict", f"PASS ({n['PASS']})", f"WARN ({n['WARN']})", f"FAIL ({n['FAIL']})",
    ]  # fmt: skip
    metric = metric_legend("novelty", np.array([0.0, 0.5, 1.0, np.nan]))
    assert metric[0][0] == "novelty 0 (min)" and metric[4][0] == "novelty 1 (max)"
    assert metric[-1][0] == "no novelty (1)"


def test_nan_episodes_are_listed_in_rerun_and_never_drawn_at_the_origin(demo, recording, tmp_path):
    rec, memory = recording
    pca_2d, pca_3d = (np.array(a, copy=True) for a in demo.embedding())
    pca_2d[[4, 9]] = np.nan
    pca_3d[[4, 9]] = np.nan
    notes = streams.log_embedding(rec, demo.report, pca_2d, pca_3d, demo.class_ids())
    assert "episode 4 · PASS" in notes["unplaced"] and "episode 9" in notes["unplaced"]
    chunks = drain(memory, tmp_path / "nan.rrd")
    text = chunks_of(chunks, "/notes/unplaced", "TextDocument:text")[0][0]
    # the two made NaN here plus the demo's own episode 50, whose action holds NaN
    assert text.startswith("3 episode(s) have no position in the embedding")
    assert "- episode 50 · FAIL · flags: non_finite" in text
    legend = chunks_of(chunks, "/embedding/legend", "Points2D:labels")[0]
    assert legend[-1] == "no features (3, not drawn: see list)"
    # the panel's scene: the same three are not drawn (never at the origin)
    points = scene_points(pca_2d, pca_3d)
    unplaced = [4, 9, demo.batch.position_of(50)]
    assert np.isnan(points[unplaced]).all() and np.isfinite(np.delete(points, unplaced, 0)).all()
    positions, _ = unplaced_episodes(
        demo.batch.episode_index, demo.report.verdicts, [[] for _ in range(60)], pca_2d
    )
    assert positions.tolist() == unplaced


def test_the_shown_episode_is_ringed_in_every_embedding_view(demo, recording, tmp_path):
    rec, memory = recording
    pca_2d, pca_3d = demo.embedding()
    position = demo.batch.position_of(31)
    streams.log_pick(rec, demo.report, position, pca_2d, pca_3d)
    chunks = drain(memory, tmp_path / "pick.rrd")
    xy = chunks_of(chunks, "/embedding/picked_2d", "Points2D:positions")[0].reshape(-1, 2)
    np.testing.assert_allclose(xy, np.repeat(pca_2d[position : position + 1], 2, 0), rtol=1e-6)
    xyz = chunks_of(chunks, "/embedding/picked_3d", "Points3D:positions")[0].reshape(-1, 3)
    np.testing.assert_allclose(xyz[0], pca_3d[position], rtol=1e-6)
    overview = chunks_of(chunks, "/overview/picked", "Points2D:positions")[0].reshape(-1, 2)
    np.testing.assert_allclose(overview[0], streams.overview_positions(demo.report)[position])
    labels = chunks_of(chunks, "/embedding/picked_2d", "Points2D:labels")[0]
    assert labels[-1] == "episode 31 (shown)"


def test_the_timeline_plays_at_the_datasets_fps(tmp_path):
    piper = load_dataset(shared_dataset("piper_act_pickplace/dataset"))
    assert piper.fps_hz == 15.0
    from layouts.inspector import inspector_blueprint

    views = blueprint_views(
        inspector_blueprint(episode_index=0, fps_hz=piper.fps_hz, n_steps=100), tmp_path / "p.rbl"
    )
    assert views["/time_panel"]["fps"] == 15.0
