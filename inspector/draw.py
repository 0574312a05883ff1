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
from inspector.panel import COLOUR_BY_FIXED
from inspector.scene import EmbeddingCloud, scene_points
from inspector.session import DatasetSession
from layouts.inspector import inspector_blueprint

__all__ = [
    "colours",
    "draw_colours",
    "draw_embedding",
    "draw_episode",
    "draw_selection",
    "draw_session",
    "episode_markdown",
    "first_flagged",
]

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
    cloud.show(scene_points(pca_2d, pca_3d), colours(session, mode)[0])
    return {}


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


def draw_colours(
    rec: rr.RecordingStream, cloud: EmbeddingCloud, session: DatasetSession, mode: str
) -> None:
    """Colour the embedding by ``mode`` (Rerun and the viser scene)."""
    scene_colours, rerun_colours = colours(session, mode)
    streams.log_embedding_colors(rec, rerun_colours, has_3d=True)
    cloud.recolor(scene_colours)


def draw_episode(
    rec: rr.RecordingStream,
    session: DatasetSession,
    position: int,
    notes: dict[str, str],
) -> None:
    """Log ``notes`` and point the views (blueprint) at the episode at ``position``."""
    result = session.report.episodes[position]
    has_3d = session.embedding()[1] is not None
    streams.log_notes(rec, notes)
    rec.send_blueprint(
        inspector_blueprint(episode_index=result.episode_index, has_3d=has_3d, notes=notes)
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
