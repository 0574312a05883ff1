"""The inspector's draw functions: a session's state → Rerun streams and the viser scene.

Stateless: each function takes the recording, the embedding cloud and the session and logs
what it is asked to; the controller (:mod:`inspector.controller`) decides when.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from inspector import streams
from inspector.classes import SELECTION_CLASSES, metric_colors, verdict_colors
from inspector.legend import (
    LegendEntry,
    metric_legend,
    selection_legend,
    verdict_legend,
    view_bounds,
)
from inspector.panel import COLOUR_BY_FIXED
from inspector.scene import EmbeddingCloud, scene_points
from inspector.session import DatasetSession
from inspector.traces import trace_groups
from inspector.video import EpisodeVideos, video_index_for
from layouts.inspector import inspector_blueprint

__all__ = [
    "colours",
    "draw_colours",
    "draw_embedding",
    "draw_episode",
    "draw_selection",
    "draw_session",
    "episode_blueprint",
    "episode_markdown",
    "episode_videos",
    "first_flagged",
    "legend_entries",
    "legend_notes",
    "log_episode",
]

# legend rows the 2-D embedding view opens with room for (title, up to 5 viridis stops, "no
# value", "no features")
LEGEND_ROWS = 9
SELECTION_RGB = np.array([rgb for _, _, rgb in SELECTION_CLASSES], dtype=np.uint8)


def draw_session(rec: rr.RecordingStream, session: DatasetSession) -> None:
    """Annotations, the overview and the verdict log of a newly opened session."""
    streams.log_annotations(rec)
    streams.log_overview(rec, session.report)
    streams.log_verdict_log(rec, session.report)


def colours(
    session: DatasetSession, mode: str
) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """(viser colours (n, 3), explicit Rerun colours (n, 3) or None for class colours)."""
    if mode == COLOUR_BY_FIXED[0] and session.index is not None:
        return SELECTION_RGB[session.class_ids()], None
    if mode == COLOUR_BY_FIXED[0]:  # no plan (live mode): Rerun's class colours = verdicts
        return verdict_colors(session.report.verdicts), None
    if mode == COLOUR_BY_FIXED[1]:
        rgb = verdict_colors(session.report.verdicts)
    else:
        rgb = metric_colors(session.report.per_episode[mode])
    return rgb, rgb


def legend_entries(session: DatasetSession, mode: str) -> list[LegendEntry]:
    """The legend of colouring ``mode``: a title row naming it, then one entry per colour.

    The same entries serve the Rerun legend and the panel (so both say the same thing).
    """
    if mode == COLOUR_BY_FIXED[0] and session.index is not None:
        title, entries = "colour = selection", selection_legend(session.counts())
    elif mode in COLOUR_BY_FIXED:
        title, entries = "colour = verdict", verdict_legend(session.report.verdicts)
    else:
        title = f"colour = {mode} (viridis)"
        entries = metric_legend(mode, session.report.per_episode[mode])
    return [(title, None), *entries]


def legend_notes(
    rec: rr.RecordingStream, session: DatasetSession, mode: str = COLOUR_BY_FIXED[0]
) -> dict[str, str]:
    """Log the 2-D embedding's legend for ``mode``; returns the unplaced-episodes note."""
    return _log_legend(rec, session, mode)


def _log_legend(rec: rr.RecordingStream, session: DatasetSession, mode: str) -> dict[str, str]:
    pca_2d = session.embedding()[0]
    return streams.log_embedding_legend(rec, session.report, legend_entries(session, mode), pca_2d)


def draw_embedding(
    rec: rr.RecordingStream, cloud: EmbeddingCloud, session: DatasetSession, mode: str
) -> dict[str, str]:
    """Log the embedding (Rerun and scene) coloured by ``mode``; returns its notes.

    Returns
    -------
    dict of str to str
        ``{"embedding": why}`` when there is no embedding to draw, else empty.
    """
    pca_2d, pca_3d = session.embedding()
    if pca_2d is None or not np.isfinite(pca_2d).all(axis=1).any():
        why = session.planner_error or "no episode has finite features"
        notes = {"embedding": f"No PCA embedding: {why}."}
        streams.log_notes(rec, notes)
        cloud.show(None, np.zeros((0, 3), np.uint8))
        return notes
    streams.log_embedding(rec, session.report, pca_2d, pca_3d, session.class_ids())
    notes = _log_legend(rec, session, mode)
    if mode != COLOUR_BY_FIXED[0]:
        streams.log_embedding_colors(rec, colours(session, mode)[1], has_3d=True)
    cloud.show(scene_points(pca_2d, pca_3d), colours(session, mode)[0])
    return notes


def draw_selection(
    rec: rr.RecordingStream,
    cloud: EmbeddingCloud,
    session: DatasetSession,
    mode: str,
    *,
    has_embedding: bool,
) -> None:
    """Re-send the embedding's class ids (the only Rerun data a retention change touches)."""
    if not has_embedding or session.index is None:
        return
    class_ids = session.class_ids()
    streams.log_selection_classes(rec, class_ids, has_3d=True)
    if mode == COLOUR_BY_FIXED[0]:
        cloud.recolor(SELECTION_RGB[class_ids])
        _log_legend(rec, session, mode)  # the counts changed


def draw_colours(
    rec: rr.RecordingStream, cloud: EmbeddingCloud, session: DatasetSession, mode: str
) -> None:
    """Colour the embedding by ``mode`` (Rerun and the viser scene)."""
    scene_colours, rerun_colours = colours(session, mode)
    streams.log_embedding_colors(rec, rerun_colours, has_3d=True)
    _log_legend(rec, session, mode)
    cloud.recolor(scene_colours)


def episode_videos(session: DatasetSession) -> EpisodeVideos:
    """The camera logger of a newly opened session (one per recording: files log once)."""
    return EpisodeVideos(video_index_for(session.batch))


def log_episode(
    rec: rr.RecordingStream,
    session: DatasetSession,
    position: int,
    videos: EpisodeVideos | None = None,
) -> dict[str, str]:
    """Log the traces and camera video of the episode at ``position``; returns its notes."""
    notes = streams.log_episode(rec, session.batch, session.report, position)
    if videos is not None:
        notes.update(videos.log_episode(rec, session.batch, position))
    return notes


def episode_blueprint(
    session: DatasetSession,
    position: int,
    notes: dict[str, str],
    *,
    videos: EpisodeVideos | None = None,
    shown_groups: list[str] | None = None,
) -> Any:
    """The layout for the episode at ``position``: its groups, cameras, fps and 2-D bounds.

    ``shown_groups`` are slugs of :func:`inspector.traces.trace_groups` ``["action"]`` (the
    panel's pick of plots); None shows every group.
    """
    result = session.report.episodes[position]
    pca_2d, pca_3d = session.embedding()
    return inspector_blueprint(
        episode_index=result.episode_index,
        has_3d=pca_3d is not None,
        notes=notes,
        groups=trace_groups(session.batch),
        shown_groups=shown_groups,
        cameras=videos.cameras if videos is not None else (),
        n_steps=int(session.batch.lengths[position]),
        fps_hz=session.batch.fps_hz,
        embedding_bounds=view_bounds(pca_2d, LEGEND_ROWS),
    )


def draw_episode(
    rec: rr.RecordingStream,
    session: DatasetSession,
    position: int,
    notes: dict[str, str],
    *,
    videos: EpisodeVideos | None = None,
    shown_groups: list[str] | None = None,
) -> None:
    """Log ``notes``, ring the episode in every embedding view and point the layout at it."""
    pca_2d, pca_3d = session.embedding()
    streams.log_notes(rec, {k: v for k, v in notes.items() if not k.endswith("/caveat")})
    streams.log_pick(rec, session.report, position, pca_2d, pca_3d)
    rec.send_blueprint(
        episode_blueprint(session, position, notes, videos=videos, shown_groups=shown_groups)
    )


def first_flagged(session: DatasetSession) -> int:
    """Position of the first FAIL episode, else the first WARN, else 0."""
    verdicts = session.report.verdicts
    for verdict in ("FAIL", "WARN"):
        hits = np.flatnonzero(verdicts == verdict)
        if hits.size:
            return int(hits[0])
    return 0


def episode_markdown(result: Any) -> str:
    """Markdown of one episode's verdict, length and flags."""
    lines = [f"**Episode {result.episode_index}: {result.verdict}** ({result.length} steps)"]
    lines += [f"- {f.kind}: {f.message}" for f in result.flags] or ["- no flags"]
    return "\n".join(lines)
