"""The ``calibra inspect`` blueprint: episode traces, overview, PCA embedding and the verdict log.

Entity paths are fixed here and in :mod:`inspector.streams` (which logs them):

- ``episodes/<episode_index>/action`` (and ``state``, ``action_spikes``, ``flags``,
  ``flag_events``) on the ``step`` timeline: one episode's traces;
- ``overview/points``: one point per episode (static), class ids = verdict;
- ``embedding/pca_2d`` and ``embedding/pca_3d``: one point per episode (static), class ids =
  selected / rejected by filter / not selected;
- ``log``: verdicts and advice as text log rows at step 0;
- ``notes/<view>``: a text document saying why a view cannot be drawn.
"""

from __future__ import annotations

from collections.abc import Mapping

import rerun.blueprint as rrb

__all__ = [
    "EMBEDDING_2D",
    "EMBEDDING_3D",
    "LOG",
    "OVERVIEW",
    "episode_root",
    "inspector_blueprint",
]

OVERVIEW = "overview/points"
EMBEDDING_2D = "embedding/pca_2d"
EMBEDDING_3D = "embedding/pca_3d"
LOG = "log"


def episode_root(episode_index: int) -> str:
    """Entity path under which one episode's traces are logged."""
    return f"episodes/{int(episode_index)}"


def _note_or(view: rrb.View, key: str, notes: Mapping[str, str], name: str) -> rrb.View:
    """``view``, or a text document explaining why it cannot be drawn."""
    if key in notes:
        return rrb.TextDocumentView(origin=f"notes/{key}", name=name)
    return view


def _episode_views(episode_index: int | None, notes: Mapping[str, str]) -> rrb.Container:
    if episode_index is None:
        return rrb.Vertical(rrb.TextDocumentView(origin="notes/episode", name="Episode"))
    root = episode_root(episode_index)
    action = rrb.TimeSeriesView(
        origin=root,
        contents=["$origin/action", "$origin/action_spikes"],
        name=f"Episode {episode_index}: action (× = jerk spike)",
    )
    state = rrb.TimeSeriesView(
        origin=root, contents=["$origin/state"], name=f"Episode {episode_index}: state"
    )
    flags = rrb.TimeSeriesView(
        origin=root,
        contents=["$origin/flags"],
        name=f"Episode {episode_index}: flagged steps (1 = inside a flagged range)",
    )
    return rrb.Vertical(
        action,
        _note_or(state, "state", notes, "State"),
        _note_or(flags, "flags", notes, "Flagged steps"),
        row_shares=[3, 2, 1],
    )


def inspector_blueprint(
    *,
    episode_index: int | None,
    has_3d: bool = True,
    notes: Mapping[str, str] | None = None,
) -> rrb.Blueprint:
    """The default inspector layout.

    Parameters
    ----------
    episode_index : int or None
        Source episode index whose traces the time-series views show; None shows
        ``notes/episode`` instead.
    has_3d : bool, default=True
        Add the 3-D PCA embedding tab.
    notes : mapping of str to str, optional
        Views that cannot be drawn (keys ``state``, ``flags``, ``embedding``), each replaced
        by a text document at ``notes/<key>`` (logged by :mod:`inspector.streams`).

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    notes = dict(notes or {})
    embedding_2d = _note_or(
        rrb.Spatial2DView(origin="embedding", contents=[f"/{EMBEDDING_2D}"], name="PCA 2-D"),
        "embedding",
        notes,
        "PCA 2-D",
    )
    tabs: list[rrb.View] = [embedding_2d]
    if has_3d and "embedding" not in notes:
        tabs.append(
            rrb.Spatial3DView(origin="embedding", contents=[f"/{EMBEDDING_3D}"], name="PCA 3-D")
        )
    tabs.append(
        rrb.Spatial2DView(
            origin="overview", name="Overview: jerk spike rate vs length (colour = verdict)"
        )
    )
    right = rrb.Vertical(
        rrb.Tabs(*tabs),
        rrb.TextLogView(
            origin="/",
            contents=[f"/{LOG}"]
            + (
                [f"/{episode_root(episode_index)}/flag_events"] if episode_index is not None else []
            ),
            name="Verdicts, advice and this episode's flag events",
        ),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(_episode_views(episode_index, notes), right, column_shares=[3, 2]),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
