"""The panel's "Views" folder: the colour legend, the trace groups shown, unplaced episodes.

The legend rows are :func:`inspector.draw.legend_entries` — the same rows Rerun's embedding
legend shows — so the panel and the viewer name the active colouring identically. One
checkbox per action trace group (:func:`inspector.traces.trace_groups`) picks the groups the
trace views show; episodes without an embedding position are listed with why
(:func:`inspector.legend.unplaced_episodes`), as Rerun's "Not in the embedding" tab does.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from typing import Any

import viser

from inspector import draw
from inspector.legend import unplaced_episodes
from inspector.traces import trace_groups

__all__ = ["ViewsPanel", "legend_html"]


def legend_html(entries: list[tuple[str, Any]]) -> str:
    """HTML of legend rows ``(label, rgb or None)``; a row without colour is a title."""
    rows = []
    for label, rgb in entries:
        text = html.escape(str(label))
        if rgb is None:
            rows.append(f"<div style='font-weight:600'>{text}</div>")
            continue
        r, g, b = (int(c) for c in rgb)
        rows.append(
            f"<div><span style='display:inline-block;width:0.9em;height:0.9em;"
            f"background:rgb({r},{g},{b});margin-right:0.4em;vertical-align:middle'></span>"
            f"{text}</div>"
        )
    return f"<div id='calibra-panel-legend' style='font-size:0.8em'>{''.join(rows)}</div>"


class ViewsPanel:
    """The "Views" folder.

    Parameters
    ----------
    server : viser.ViserServer
    on_groups : callable
        Called when the user changes the trace groups shown.
    order : float or None
        Where the folder goes among the panel's folders.
    """

    def __init__(
        self, server: viser.ViserServer, *, on_groups: Callable[[], None], order: float | None
    ) -> None:
        self._server, self._on_groups = server, on_groups
        self._boxes: dict[str, Any] = {}
        self._folder = server.gui.add_folder("Views", order=order)
        with self._folder:
            self.gui_legend = server.gui.add_html("")
            self.gui_unplaced = server.gui.add_markdown("")
            self._groups_folder = server.gui.add_folder("Trace groups shown")

    def show(self, session: Any) -> None:
        """A newly opened session: one checkbox per action trace group, the unplaced list."""
        for box in self._boxes.values():
            box.remove()
        self._boxes = {}
        with self._groups_folder:
            for group in trace_groups(session.batch).get("action", []):
                box = self._server.gui.add_checkbox(group.label, initial_value=True)
                box.on_update(lambda _: self._on_groups())
                self._boxes[group.slug] = box
        report = session.report
        kinds = [[f.kind for f in e.flags] for e in report.episodes]
        _, text = unplaced_episodes(
            session.batch.episode_index, report.verdicts, kinds, session.embedding()[0]
        )
        self.gui_unplaced.content = text

    def shown_groups(self) -> list[str] | None:
        """Slugs of the ticked groups (None: all of them, the default)."""
        ticked = [slug for slug, box in self._boxes.items() if box.value]
        return None if len(ticked) == len(self._boxes) else ticked

    def legend(self, session: Any, mode: str) -> None:
        """Show the legend of colouring ``mode`` (the rows Rerun's legend shows)."""
        self.gui_legend.content = legend_html(draw.legend_entries(session, mode))
