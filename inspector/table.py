"""All episodes at a glance: one row per episode, sortable, filterable, one page at a time.

Sorting is a precomputed argsort per column (computed once per column, on first use), a
filter is one boolean mask, and a page is a slice of the sorted, filtered order, so sorting
or paging 50,000 episodes is a few vectorized operations plus the HTML of one page. Cells are
coloured against the audit's thresholds: a metric cell is red (amber) when the episode has a
FAIL (WARN) flag whose claim tests that metric — the audit already compared it with the
claim's threshold, so the table never re-derives one.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FILTERS", "KEY_METRICS", "EpisodeTable"]

# metrics shown (when the report has them); the sort column is shown too when it is another
KEY_METRICS = ("length", "jerk_spike_rate", "dropout_rate", "idle_rate", "novelty")
FILTERS = ("all", "FAIL", "WARN", "PASS", "flagged", "marked")
FIXED_COLUMNS = ("episode", "verdict", "mark", "flags")
# short headers so a page fits the panel (the full name is the header's tooltip)
SHORT_HEADERS = {
    "episode": "ep", "verdict": "verdict", "mark": "mark", "flags": "flags", "length": "steps",
    "jerk_spike_rate": "spikes", "dropout_rate": "dropout", "idle_rate": "idle",
    "novelty": "novelty",
}  # fmt: skip
_VERDICT_RANK = {"PASS": 0, "WARN": 1, "FAIL": 2}
_CELL = {1: "background:#fde9c4", 2: "background:#f8c9c4"}  # WARN amber, FAIL red
_VERDICT_STYLE = {"PASS": "color:#2b6cb0", "WARN": "color:#b7791f", "FAIL": "color:#c53030"}


@dataclass
class EpisodeTable:
    """The table's data and state (no viser here; :mod:`inspector.table_panel` shows it).

    Parameters
    ----------
    report : DiagnosticReport
    page_size : int, default=15

    Attributes
    ----------
    sort_column : str
    descending : bool
    filter : str
        One of :data:`FILTERS` or ``"flag: <kind>"``.
    page : int
        Zero-based.
    """

    report: Any
    page_size: int = 15
    sort_column: str = "episode"
    descending: bool = False
    filter: str = "all"
    page: int = 0
    marks: NDArray[np.int8] = field(init=False)
    _sorted: dict[tuple[str, bool], NDArray[np.int64]] = field(init=False, default_factory=dict)
    _visible: NDArray[np.int64] = field(init=False)

    def __post_init__(self) -> None:
        episodes = self.report.episodes
        n = len(episodes)
        self.episode_index = np.fromiter((e.episode_index for e in episodes), np.int64, n)
        self.verdict_rank = np.vectorize(_VERDICT_RANK.get, otypes=[np.int8])(
            np.asarray(self.report.verdicts)
        ) if n else np.zeros(0, np.int8)  # fmt: skip
        self.n_flags = np.fromiter((len(e.flags) for e in episodes), np.int64, n)
        self.marks = np.zeros(n, dtype=np.int8)  # 0 none, 1 keep, 2 drop
        per_episode = self.report.per_episode
        self.metrics = tuple(sorted(per_episode))
        self.values = {m: np.asarray(per_episode[m], dtype=np.float64) for m in self.metrics}
        self.flag_kinds = tuple(self.report.flag_counts())
        self._severity: dict[str, NDArray[np.int8]] = {}
        self._kind_masks: dict[str, NDArray[np.bool_]] = {}
        self._flagged_positions = np.flatnonzero(self.n_flags)
        self._refresh()

    # -- columns -------------------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        """Every sortable column: the fixed ones, then the report's metrics."""
        return FIXED_COLUMNS + self.metrics

    @property
    def shown_metrics(self) -> tuple[str, ...]:
        """Metric columns on the page: the key metrics present, plus the sort column."""
        shown = tuple(m for m in KEY_METRICS if m in self.values)
        if self.sort_column in self.values and self.sort_column not in shown:
            shown += (self.sort_column,)
        return shown

    def _key(self, column: str) -> NDArray:
        if column == "episode":
            return self.episode_index
        if column == "verdict":
            return self.verdict_rank
        if column == "mark":
            return self.marks
        if column == "flags":
            return self.n_flags
        return self.values[column]

    def order(self, column: str, *, descending: bool = False) -> NDArray[np.int64]:
        """Positions sorted by ``column`` (stable: ties by position; NaN last), computed once."""
        if (column, descending) not in self._sorted:
            if column not in self.columns:
                raise KeyError(f"no column {column!r}")
            key = self._key(column).astype(np.float64)
            order = np.argsort(-key if descending else key, kind="stable").astype(np.int64)
            self._sorted[column, descending] = order
        return self._sorted[column, descending]

    def severity(self, metric: str) -> NDArray[np.int8]:
        """0 / 1 (WARN) / 2 (FAIL) per episode: the worst flag whose claim tests ``metric``."""
        if metric not in self._severity:
            out = np.zeros(len(self.episode_index), dtype=np.int8)
            suffix = "." + metric
            for p in self._flagged_positions.tolist():
                for f in self.report.episodes[p].flags:
                    if f.claim and f.claim.endswith(suffix):
                        out[p] = max(out[p], _VERDICT_RANK.get(f.severity, 0))
            self._severity[metric] = out
        return self._severity[metric]

    def keep_view_of(self, previous: EpisodeTable | None) -> EpisodeTable:
        """Take over ``previous``'s sort, filter and page (live mode's growing table)."""
        if previous is not None:
            self.sort_column, self.descending = previous.sort_column, previous.descending
            has_filter = previous.filter in FILTERS or previous.filter[6:] in self.flag_kinds
            self.filter = previous.filter if has_filter else "all"
            self.page = previous.page
            self._refresh()
        return self

    # -- state changes -------------------------------------------------------------------
    def set_marks(self, codes: NDArray[np.int8]) -> None:
        """Mark code per episode position (0 none, 1 keep, 2 drop); re-sorts the mark column."""
        self.marks = np.asarray(codes, dtype=np.int8)
        self._sorted.pop(("mark", False), None)
        self._sorted.pop(("mark", True), None)
        self._refresh()

    def set_sort(self, column: str, *, descending: bool) -> None:
        """Sort by ``column``; back to the first page."""
        self.order(column)  # validates
        self.sort_column, self.descending, self.page = column, descending, 0
        self._refresh()

    def set_filter(self, name: str) -> None:
        """Filter by verdict, flagged, marked, or ``"flag: <kind>"``; back to the first page."""
        self._mask(name)  # validates
        self.filter, self.page = name, 0
        self._refresh()

    def set_page(self, page: int) -> None:
        """Go to ``page`` (clipped to the pages there are)."""
        self.page = int(min(max(page, 0), self.n_pages - 1))

    def _mask(self, name: str) -> NDArray[np.bool_] | None:
        if name == "all":
            return None
        if name in _VERDICT_RANK:
            return self.verdict_rank == _VERDICT_RANK[name]
        if name == "flagged":
            return self.n_flags > 0
        if name == "marked":
            return self.marks > 0
        if name.startswith("flag: ") and name[6:] in self.flag_kinds:
            if name not in self._kind_masks:  # once per kind: a pass over flagged episodes
                kind, mask = name[6:], np.zeros(len(self.episode_index), dtype=bool)
                for p in self._flagged_positions.tolist():
                    mask[p] = any(f.kind == kind for f in self.report.episodes[p].flags)
                self._kind_masks[name] = mask
            return self._kind_masks[name]
        raise KeyError(f"no filter {name!r}")

    def _refresh(self) -> None:
        order = self.order(self.sort_column, descending=self.descending)
        mask = self._mask(self.filter)
        self._visible = order if mask is None else order[mask[order]]
        self.page = int(min(self.page, self.n_pages - 1))

    # -- reading -------------------------------------------------------------------------
    @property
    def n_visible(self) -> int:
        """Episodes that pass the filter."""
        return int(self._visible.size)

    @property
    def n_pages(self) -> int:
        """Pages of the filtered episodes (at least 1)."""
        return max(1, -(-self.n_visible // self.page_size))

    def page_positions(self) -> NDArray[np.int64]:
        """Episode positions on the current page, in table order."""
        start = self.page * self.page_size
        return self._visible[start : start + self.page_size]

    def page_of(self, position: int) -> int | None:
        """The page that holds episode ``position`` under the current sort and filter."""
        hits = np.flatnonzero(self._visible == position)
        return None if hits.size == 0 else int(hits[0] // self.page_size)

    def html(self, *, current: int | None = None) -> str:
        """The current page as an HTML table (``current``: the shown episode, highlighted)."""
        metrics = self.shown_metrics
        head = "".join(
            f"<th style='padding:1px 3px' title='{html.escape(c)}'>"
            f"{html.escape(SHORT_HEADERS.get(c, _shorten(c, 10)))}"
            f"{(' ▼' if self.descending else ' ▲') if c == self.sort_column else ''}</th>"
            for c in FIXED_COLUMNS + metrics
        )
        rows = [self._row(int(p), metrics, current) for p in self.page_positions()]
        caption = (
            f"{self.n_visible} of {len(self.episode_index)} episodes · page {self.page + 1} of "
            f"{self.n_pages}"
        )
        return (
            "<div id='calibra-episode-table' style='overflow-x:auto;font-size:0.72em'>"
            f"<div class='calibra-table-caption'>{caption}</div>"
            "<table style='border-collapse:collapse;white-space:nowrap'>"
            f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
        )

    def _row(self, p: int, metrics: tuple[str, ...], current: int | None) -> str:
        result = self.report.episodes[p]
        kinds = ", ".join(dict.fromkeys(f.kind for f in result.flags))
        mark = ("", "keep", "drop")[int(self.marks[p])]
        style = " style='outline:2px solid #2b6cb0'" if p == current else ""
        cells = [
            f"<td>{result.episode_index}</td>",
            f"<td style='{_VERDICT_STYLE.get(result.verdict, '')};font-weight:600'>"
            f"{result.verdict}</td>",
            f"<td>{mark}</td>",
            f"<td title='{html.escape(kinds)}'>{html.escape(_shorten(kinds, 16))}</td>",
        ]
        for m in metrics:
            colour = _CELL.get(int(self.severity(m)[p]), "")
            cells.append(f"<td style='text-align:right;{colour}'>{_fmt(self.values[m][p])}</td>")
        return f"<tr data-episode='{result.episode_index}'{style}>{''.join(cells)}</tr>"


def _fmt(value: float) -> str:
    if not np.isfinite(value):
        return "–"
    if value == int(value) and abs(value) < 1e6:
        return str(int(value))
    return f"{value:.3g}"


def _shorten(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"
