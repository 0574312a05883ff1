"""The panel's episode table and manual-mark controls (viser handles; logic in :mod:`.table`).

The table is one page of HTML (``gui.add_html``) with sort, order, filter and page controls;
"Show row" picks an episode of the page. "Mark shown episode" marks the episode on view keep
or drop (or clears it). The controller passes the two callbacks and runs them under its lock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from inspector.table import FILTERS, EpisodeTable

__all__ = ["MARK_OPTIONS", "NO_ROW", "TablePanel"]

NO_ROW = "(choose a row)"
MARK_OPTIONS = ("keep", "drop", "clear")
PAGE_OPTIONS = ("◀ prev", "next ▶")


class TablePanel:
    """The "All episodes" folder.

    Parameters
    ----------
    server : viser.ViserServer
    on_choose : callable taking int
        Show the episode at this position.
    on_mark : callable taking str or None
        Mark the shown episode ``"keep"``, ``"drop"`` or unmark it (None).
    order : float or None
        Where the folder goes among the panel's folders (None: last).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        on_choose: Callable[[int], None],
        on_mark: Callable[[str | None], None],
        order: float | None = None,
    ) -> None:
        gui = server.gui
        self.table: EpisodeTable | None = None
        self.current: int | None = None
        self._syncing = False
        self._rows: dict[str, int] = {}
        with gui.add_folder("All episodes", order=order):
            self.gui_sort = gui.add_dropdown("Sort by", options=("episode",))
            self.gui_descending = gui.add_checkbox("Descending", initial_value=False)
            self.gui_filter = gui.add_dropdown("Show", options=FILTERS)
            self.gui_page = gui.add_button_group("Page", options=PAGE_OPTIONS)
            self.gui_table = gui.add_html("<p><em>no dataset open</em></p>")
            self.gui_row = gui.add_dropdown("Show row", options=(NO_ROW,))
            self.gui_mark = gui.add_button_group("Mark shown episode", options=MARK_OPTIONS)
            self.gui_mark_info = gui.add_markdown("")
        self.gui_sort.on_update(lambda _: self._quiet(self._on_sort))
        self.gui_descending.on_update(lambda _: self._quiet(self._on_sort))
        self.gui_filter.on_update(lambda _: self._quiet(self._on_filter))
        self.gui_page.on_click(lambda event: self._quiet(self._on_page, event.target.value))
        self.gui_row.on_update(lambda _: self._quiet(self._on_row, on_choose))
        self.gui_mark.on_click(lambda event: on_mark(_mark_of(event.target.value)))

    def _quiet(self, fn: Callable[..., None], *args: Any) -> None:
        if self._syncing or self.table is None:
            return
        fn(*args)

    def show(self, table: EpisodeTable | None, *, current: int | None = None) -> None:
        """Show ``table`` (a newly opened dataset) from its first page."""
        self.table, self.current = table, current
        if table is None:
            self.gui_table.content = "<p><em>no dataset open</em></p>"
            return
        with self._synced():
            self.gui_sort.options = table.columns
            self.gui_sort.value = table.sort_column
            self.gui_filter.options = FILTERS + tuple(f"flag: {k}" for k in table.flag_kinds)
            self.gui_filter.value = table.filter
        self.refresh(current)

    def refresh(self, current: int | None = None) -> None:
        """Redraw the page (``current``: the episode on view, highlighted)."""
        table = self.table
        if table is None:
            return
        self.current = current
        self.gui_table.content = table.html(current=current)
        report = table.report
        self._rows = {NO_ROW: -1}
        for p in table.page_positions().tolist():
            result = report.episodes[p]
            self._rows[f"{result.episode_index} · {result.verdict}"] = p
        with self._synced():
            self.gui_row.options = tuple(self._rows)
            self.gui_row.value = NO_ROW

    def _on_sort(self) -> None:
        self.table.set_sort(self.gui_sort.value, descending=bool(self.gui_descending.value))
        self.refresh(self.current)

    def _on_filter(self) -> None:
        self.table.set_filter(self.gui_filter.value)
        self.refresh(self.current)

    def _on_page(self, which: str) -> None:
        step = -1 if which == PAGE_OPTIONS[0] else 1
        self.table.set_page(self.table.page + step)
        self.refresh(self.current)

    def _on_row(self, on_choose: Callable[[int], None]) -> None:
        position = self._rows.get(self.gui_row.value, -1)
        if position >= 0:
            on_choose(position)

    def _synced(self) -> _Syncing:
        return _Syncing(self)


class _Syncing:
    """Context in which handle updates are ours, not the user's."""

    def __init__(self, panel: TablePanel) -> None:
        self.panel, self.previous = panel, False

    def __enter__(self) -> None:
        self.previous, self.panel._syncing = self.panel._syncing, True

    def __exit__(self, *exc: object) -> None:
        self.panel._syncing = self.previous


def _mark_of(option: str) -> str | None:
    return None if option == "clear" else option
