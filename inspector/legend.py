"""What each colouring means, where the 2-D views open, and which episodes have no position.

Pure functions (no Rerun, no viser): :mod:`inspector.streams` draws the legends inside the
views and the panel can show the same entries, so both say the same thing.

- Legend entries per colouring: selection (selected / not selected / rejected by filter),
  verdict (PASS / WARN / FAIL) or a metric (viridis stops with their values), with counts.
- Bounds: a 2-D view opens on every finite point plus a margin and a legend column on the
  right, so no point starts off-screen.
- Episodes without a finite embedding position (NaN features) are listed with why, never
  drawn at the origin, in both Rerun and the panel.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from inspector.classes import SELECTION_CLASSES, VERDICT_CLASSES, metric_colors

__all__ = [
    "LegendEntry",
    "legend_positions",
    "metric_legend",
    "selection_legend",
    "unplaced_episodes",
    "verdict_legend",
    "view_bounds",
]

# (label, RGB); RGB None is a title row (a label without a swatch)
LegendEntry = tuple[str, tuple[int, int, int] | None]
NO_VALUE_RGB = (110, 110, 110)  # metric_colors' colour for NaN
_MARGIN = 0.06  # of the data span, around the points
_LEGEND_WIDTH = 0.7  # of the data span: the legend column right of the points
_ROW = 0.075  # legend row height, of the data span


def selection_legend(counts: dict[str, int]) -> list[LegendEntry]:
    """Entries of the selection colouring with ``counts`` (keys of ``SelectionIndex.counts``)."""
    keys = {
        "not selected": "not_selected",
        "selected": "selected",
        "rejected by filter": "filtered",
    }
    order = ("selected", "not selected", "rejected by filter")
    rgb = {label: colour for _, label, colour in SELECTION_CLASSES}
    return [(f"{label} ({counts.get(keys[label], 0)})", rgb[label]) for label in order]


def verdict_legend(verdicts: NDArray[np.str_]) -> list[LegendEntry]:
    """Entries of the verdict colouring, with the number of episodes of each verdict."""
    verdicts = np.asarray(verdicts)
    rgb = {label: colour for _, label, colour in VERDICT_CLASSES}
    return [(f"{v} ({int((verdicts == v).sum())})", rgb[v]) for v in ("PASS", "WARN", "FAIL")]


def metric_legend(name: str, values: NDArray[np.float64], n_stops: int = 5) -> list[LegendEntry]:
    """Viridis entries of a metric: ``n_stops`` values from min to max, plus "no value"."""
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    entries: list[LegendEntry] = []
    if finite.size:
        stops = np.linspace(finite.min(), finite.max(), n_stops if np.ptp(finite) > 0 else 1)
        colours = metric_colors(np.concatenate([[finite.min(), finite.max()], stops]))[2:]
        for k, (value, rgb) in enumerate(zip(stops, colours, strict=True)):
            end = " (min)" if k == 0 else (" (max)" if k == len(stops) - 1 else "")
            entries.append((f"{name} {value:.3g}{end}", tuple(int(c) for c in rgb)))
    n_missing = int(values.size - finite.size)
    if n_missing:
        entries.append((f"no {name} ({n_missing})", NO_VALUE_RGB))
    return entries


def view_bounds(
    points: NDArray[np.float64] | None, n_legend: int = 0
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """((x0, x1), (y0, y1)) holding every finite point of ``points`` (n, 2) and the legend.

    A margin of 6 % of the span on every side; with ``n_legend`` entries, a legend column of
    70 % of the x span on the right (tall enough for the rows). None without a finite point.
    """
    if points is None:
        return None
    points = np.asarray(points, dtype=np.float64)
    finite = points[np.isfinite(points).all(axis=1)]
    if finite.size == 0:
        return None
    low, high = finite.min(axis=0), finite.max(axis=0)
    span = np.where(high - low > 0, high - low, 1.0)
    x0, y0 = low - _MARGIN * span
    x1, y1 = high + _MARGIN * span
    if n_legend:
        x1 += _LEGEND_WIDTH * span[0]
        y1 = max(y1, low[1] + (n_legend + 1) * _ROW * span[1])
    return (float(x0), float(x1)), (float(y0), float(y1))


def legend_positions(points: NDArray[np.float64] | None, n_legend: int) -> NDArray[np.float64]:
    """Where the legend's ``n_legend`` swatches go: a column right of the finite points, (n, 2).

    Rows run downwards (Rerun's 2-D y axis points down) from the top of the points.
    """
    points = np.zeros((0, 2)) if points is None else np.asarray(points, dtype=np.float64)
    finite = points[np.isfinite(points).all(axis=1)]
    low, high = (
        (finite.min(axis=0), finite.max(axis=0)) if finite.size else (np.zeros(2), np.ones(2))
    )
    span = np.where(high - low > 0, high - low, 1.0)
    x = high[0] + (_MARGIN + 0.3) * span[0]  # labels are centred on their swatch
    y = low[1] + (np.arange(n_legend) + 0.5) * _ROW * span[1]
    return np.column_stack([np.full(n_legend, x), y])


def unplaced_episodes(
    episode_index: Mapping[int, int] | NDArray[np.int64],
    verdicts: Mapping[int, str] | NDArray[np.str_],
    flags: Mapping[int, list[str]] | list[list[str]],
    points: NDArray[np.float64] | None,
) -> tuple[NDArray[np.int64], str]:
    """Positions of episodes without a finite embedding position and a note saying why.

    Parameters
    ----------
    episode_index, verdicts : ndarray of shape (n_episodes,), or a mapping position -> value
        Only the unplaced positions are read, so a mapping of those suffices.
    flags : list of list of str, or a mapping position -> list of str
        Each episode's flag kinds (a NaN action or a dead dimension explains NaN features).
    points : ndarray of shape (n_episodes, k) or None

    Returns
    -------
    positions : ndarray of int64
    text : str
        Markdown listing each such episode; empty when every episode has a position.
    """
    if points is None:
        return np.zeros(0, dtype=np.int64), ""
    positions = np.flatnonzero(~np.isfinite(np.asarray(points, dtype=np.float64)).all(axis=1))
    if positions.size == 0:
        return positions, ""
    lines = [
        f"{positions.size} episode(s) have no position in the embedding: their coreset "
        "features are not finite (NaN), so they are listed here and not drawn.",
        "",
    ]
    for p in positions:
        kinds = ", ".join(flags[int(p)]) or "no flag"
        lines.append(f"- episode {int(episode_index[p])} · {verdicts[p]} · flags: {kinds}")
    return positions.astype(np.int64), "\n".join(lines)
