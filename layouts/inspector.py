"""The ``calibra inspect`` blueprint: camera video, grouped traces, embedding, overview, log.

Entity paths are fixed here and logged by :mod:`inspector.streams`, :mod:`inspector.traces`
and :mod:`inspector.video`:

- ``episodes/<i>/action/<group>`` and ``episodes/<i>/state/<group>`` on the ``step`` timeline:
  one plot per dimension group; ``…/action/<group>/jerk_spikes`` and
  ``…/action/<group>/flag/<kind>`` draw the audit's findings on the traces;
  ``episodes/<i>/flag_events``: a text event at each flagged range's start;
- ``episodes/<i>/video/<camera>``: one video frame reference per row (``step`` timeline) into
  the static asset ``videos/<camera>/<file>``;
- ``overview/points`` (class ids = verdict), ``overview/legend``, ``overview/picked``;
- ``embedding/pca_2d``, ``embedding/pca_3d`` (class ids = selection), ``embedding/legend``,
  ``embedding/picked_2d``, ``embedding/picked_3d``;
- ``log``: verdicts and advice; ``notes/<view>``: why a view cannot be drawn.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import rerun.blueprint as rrb
from rerun.encodings import TimeRange, TimeRangeBoundary

__all__ = [
    "EMBEDDING_2D",
    "EMBEDDING_3D",
    "EMBEDDING_LEGEND",
    "EMBEDDING_PICK_2D",
    "EMBEDDING_PICK_3D",
    "LOG",
    "OVERVIEW",
    "OVERVIEW_BOUNDS",
    "OVERVIEW_LEGEND",
    "OVERVIEW_PICK",
    "UNPLACED_NOTE",
    "camera_name",
    "entity_part",
    "episode_root",
    "inspector_blueprint",
    "video_asset_path",
    "video_note_key",
    "video_path",
]

OVERVIEW = "overview/points"
OVERVIEW_LEGEND = "overview/legend"
OVERVIEW_PICK = "overview/picked"
EMBEDDING_2D = "embedding/pca_2d"
EMBEDDING_3D = "embedding/pca_3d"
EMBEDDING_LEGEND = "embedding/legend"
EMBEDDING_PICK_2D = "embedding/picked_2d"
EMBEDDING_PICK_3D = "embedding/picked_3d"
LOG = "log"
UNPLACED_NOTE = "unplaced"
# the overview's points lie in [0, 1]²; its legend sits right of them (x ≈ 1.08 … 1.5)
OVERVIEW_BOUNDS = ((-0.05, 1.55), (-0.06, 1.06))
# room right of the last step, where each trace plot's legend sits over no data
LEGEND_ROOM = 0.28


def episode_root(episode_index: int) -> str:
    """Entity path under which one episode's traces are logged."""
    return f"episodes/{int(episode_index)}"


def entity_part(text: str) -> str:
    """``text`` as one plain entity-path part (letters, digits, ``_`` and ``-``)."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "_"


def camera_name(camera: str) -> str:
    """Short camera name for titles (``observation.images.cam_high`` → ``cam_high``)."""
    return camera.removeprefix("observation.images.").removeprefix("observation.image.")


def video_path(root: str, camera: str) -> str:
    """Entity of one camera's frame references for the episode at ``root``."""
    return f"{root}/video/{entity_part(camera)}"


def video_asset_path(camera: str, relative_file: str) -> str:
    """Entity of the static video asset of one file (shared by the episodes it holds)."""
    return f"videos/{entity_part(camera)}/{entity_part(relative_file)}"


def video_note_key(camera: str) -> str:
    """``notes`` key (and ``notes/<key>`` entity) of one camera's "cannot show" note."""
    return f"video/{entity_part(camera)}"


def _note_or(view: rrb.View, key: str, notes: Mapping[str, str], name: str) -> rrb.View:
    """``view``, or a text document explaining why it cannot be drawn."""
    if key in notes:
        return rrb.TextDocumentView(origin=f"notes/{key}", name=name)
    return view


def _pairs(groups: Sequence[Any]) -> list[tuple[str, str]]:
    """(label, slug) of trace groups given as TraceGroup objects or pairs."""
    return [(g.label, g.slug) if hasattr(g, "slug") else (str(g[0]), str(g[1])) for g in groups]


def _time_axis(n_steps: int | None) -> rrb.TimeAxis | None:
    if not n_steps:
        return None
    end = round(n_steps * (1 + LEGEND_ROOM))
    view = TimeRange(
        start=TimeRangeBoundary.absolute(seq=0), end=TimeRangeBoundary.absolute(seq=end)
    )
    # independent: a linked axis follows the global time view and ignores its own range
    return rrb.TimeAxis(view_range=view, link="Independent")


def _plot(origin: str, name: str, n_steps: int | None) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin=origin,
        contents="$origin/**",
        name=name,
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
        axis_x=_time_axis(n_steps),
    )


def _videos(root: str, cameras: Sequence[str], notes: Mapping[str, str]) -> list[rrb.View]:
    views = []
    for camera in cameras:
        key = video_note_key(camera)
        name = f"camera {camera_name(camera)}"
        caveat = notes.get(f"{key}/caveat")
        view = rrb.Spatial2DView(
            origin=video_path(root, camera), name=name + (f" · {caveat}" if caveat else "")
        )
        views.append(_note_or(view, key, notes, name))
    return views


def _episode_views(
    episode_index: int | None,
    notes: Mapping[str, str],
    groups: Mapping[str, list[tuple[str, str]]],
    cameras: Sequence[str],
    n_steps: int | None,
) -> rrb.Container:
    if episode_index is None:
        return rrb.Vertical(rrb.TextDocumentView(origin="notes/episode", name="Episode"))
    root = episode_root(episode_index)
    action = groups.get("action") or [("action", "")]
    plots = [
        _plot(
            f"{root}/action/{slug}".rstrip("/"), f"Episode {episode_index} action: {label}", n_steps
        )
        for label, slug in action
    ]
    traces = (
        plots[0] if len(plots) == 1 else rrb.Grid(*plots, grid_columns=1 if len(plots) < 3 else 2)
    )
    parts: list[rrb.Container | rrb.View] = []
    shares: list[float] = []
    videos = _videos(root, cameras, notes)
    if videos:
        parts.append(videos[0] if len(videos) == 1 else rrb.Horizontal(*videos))
        shares.append(2.0)
    parts.append(traces)
    shares.append(3.0)
    if "state" in notes:
        parts.append(rrb.TextDocumentView(origin="notes/state", name="State"))
    else:
        state = [
            _plot(
                f"{root}/state/{slug}".rstrip("/"),
                f"Episode {episode_index} state: {label}",
                n_steps,
            )
            for label, slug in groups.get("state") or [("state", "")]
        ]
        parts.append(state[0] if len(state) == 1 else rrb.Tabs(*state))
    shares.append(1.5)
    return rrb.Vertical(*parts, row_shares=shares)


def _bounds(bounds: tuple[tuple[float, float], tuple[float, float]] | None) -> Any:
    if bounds is None:
        return None
    (x0, x1), (y0, y1) = bounds
    return rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1])


def _embedding_tabs(has_3d: bool, notes: Mapping[str, str], bounds: Any) -> list[rrb.View]:
    embedding_2d = _note_or(
        rrb.Spatial2DView(
            origin="embedding",
            contents=[f"/{EMBEDDING_2D}", f"/{EMBEDDING_LEGEND}", f"/{EMBEDDING_PICK_2D}"],
            name="PCA 2-D (legend on the right names the colouring)",
            visual_bounds=_bounds(bounds),
        ),
        "embedding",
        notes,
        "PCA 2-D",
    )
    tabs: list[rrb.View] = [embedding_2d]
    if has_3d and "embedding" not in notes:
        tabs.append(
            rrb.Spatial3DView(
                origin="embedding",
                contents=[f"/{EMBEDDING_3D}", f"/{EMBEDDING_PICK_3D}"],
                name="PCA 3-D (colours as in the 2-D legend)",
            )
        )
    tabs.append(
        rrb.Spatial2DView(
            origin="overview",
            name="Overview: jerk spike rate vs length · colour = verdict",
            visual_bounds=_bounds(OVERVIEW_BOUNDS),
        )
    )
    if UNPLACED_NOTE in notes:
        tabs.append(
            rrb.TextDocumentView(origin=f"notes/{UNPLACED_NOTE}", name="Not in the embedding")
        )
    return tabs


def inspector_blueprint(
    *,
    episode_index: int | None,
    has_3d: bool = True,
    notes: Mapping[str, str] | None = None,
    groups: Mapping[str, Sequence[Any]] | None = None,
    shown_groups: Sequence[str] | None = None,
    cameras: Sequence[str] = (),
    n_steps: int | None = None,
    fps_hz: float | None = None,
    embedding_bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> rrb.Blueprint:
    """The default inspector layout.

    Parameters
    ----------
    episode_index : int or None
        Source episode index whose traces the views show; None shows ``notes/episode``.
    has_3d : bool, default=True
        Add the 3-D PCA embedding tab.
    notes : mapping of str to str, optional
        Views that cannot be drawn (keys ``state``, ``embedding``, ``video/<camera>``,
        ``unplaced``), each replaced by (or shown as) a text document at ``notes/<key>``.
    groups : mapping of str to sequence of TraceGroup or (label, slug), optional
        ``"action"`` and ``"state"`` plot groups (:func:`inspector.traces.trace_groups`);
        None: one plot per channel at ``…/action`` and ``…/state``.
    shown_groups : sequence of str, optional
        Slugs of the action groups to show (the panel's pick); None shows all.
    cameras : sequence of str
        Camera feature keys; one video view each (or its note).
    n_steps : int, optional
        Episode length: the trace plots open on steps 0 … n_steps plus room for the legend.
    fps_hz : float, optional
        The dataset's rate: the ``step`` timeline plays at this many steps per second.
    embedding_bounds : ((x0, x1), (y0, y1)), optional
        What the 2-D embedding view opens on (all its points and its legend).

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    notes = dict(notes or {})
    pairs = {channel: _pairs(g) for channel, g in (groups or {}).items()}
    if shown_groups is not None and pairs.get("action"):
        picked = [p for p in pairs["action"] if p[1] in set(shown_groups)]
        pairs["action"] = picked or pairs["action"][:1]
    tabs = _embedding_tabs(has_3d, notes, embedding_bounds)
    log_contents = [f"/{LOG}"]
    if episode_index is not None:
        log_contents.append(f"/{episode_root(episode_index)}/flag_events")
    right = rrb.Vertical(
        rrb.Tabs(*tabs),
        rrb.TextLogView(
            origin="/",
            contents=log_contents,
            name="Verdicts, advice and this episode's flag events",
        ),
        row_shares=[3, 2],
    )
    left = _episode_views(episode_index, notes, pairs, cameras, n_steps)
    parts: list[Any] = [
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.SelectionPanel(state="collapsed"),
    ]
    if fps_hz:
        parts.append(rrb.TimePanel(timeline="step", fps=float(fps_hz)))
    return rrb.Blueprint(*parts, collapse_panels=False)
