"""Class ids of episodes (selection, verdict) and colours for the colour-by menu.

A coreset selection at any retention is a prefix of the plan's greedy order, so a
:class:`SelectionIndex` stores every episode's rank once; the class ids for ``n_keep``
episodes are then one vectorized comparison (no recomputation when the slider moves).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FILTERED",
    "NOT_SELECTED",
    "SELECTED",
    "SELECTION_CLASSES",
    "VERDICT_CLASSES",
    "VERDICT_CLASS_IDS",
    "SelectionIndex",
    "metric_colors",
    "verdict_colors",
]

NOT_SELECTED, SELECTED, FILTERED = 0, 1, 2
# (class id, label, RGB) for rerun.AnnotationContext. Selection uses blue / grey / purple so
# that it never reads as a verdict (green / amber / red below): a colour means one thing.
SELECTION_CLASSES = (
    (NOT_SELECTED, "not selected", (160, 160, 160)),
    (SELECTED, "selected", (40, 120, 230)),
    (FILTERED, "rejected by filter", (160, 70, 210)),
)
# verdict classes, in the sorted order FAIL < PASS < WARN (for np.searchsorted)
VERDICT_CLASS_IDS = np.array([12, 10, 11], dtype=np.uint16)
VERDICT_CLASSES = (
    (10, "PASS", (60, 160, 90)),
    (11, "WARN", (235, 160, 30)),
    (12, "FAIL", (210, 45, 45)),
)
_VERDICT_RGB = {label: rgb for _, label, rgb in VERDICT_CLASSES}
# viridis at 0, 0.25, 0.5, 0.75, 1
_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], np.float64
)


@dataclass(frozen=True)
class SelectionIndex:
    """Rank of every episode in a coreset order, for prefix selections.

    Attributes
    ----------
    rank : ndarray of shape (n_episodes,), int64
        Position of the episode in the order; ``n_episodes`` for episodes not in it.
    filtered : ndarray of shape (n_episodes,), bool
        Removed by the quality filter.
    n_ranked : int
        Length of the order (the most episodes any retention can select).
    """

    rank: NDArray[np.int64]
    filtered: NDArray[np.bool_]
    n_ranked: int

    @classmethod
    def from_order(
        cls, order: NDArray[np.int64], filtered: Mapping[int, str], n_episodes: int
    ) -> SelectionIndex:
        """Index ``order`` (episode positions, rank order) and the filtered positions."""
        order = np.asarray(order, dtype=np.int64)
        rank = np.full(n_episodes, n_episodes, dtype=np.int64)
        rank[order] = np.arange(order.size, dtype=np.int64)
        mask = np.zeros(n_episodes, dtype=bool)
        mask[np.fromiter(filtered.keys(), dtype=np.int64, count=len(filtered))] = True
        return cls(rank=rank, filtered=mask, n_ranked=int(order.size))

    def class_ids(self, n_keep: int) -> NDArray[np.uint16]:
        """Class id per episode when the first ``n_keep`` of the order are kept, (n_episodes,)."""
        out = (self.rank < n_keep).astype(np.uint16)  # SELECTED = 1, NOT_SELECTED = 0
        out[self.filtered] = FILTERED
        return out

    def counts(self, n_keep: int) -> dict[str, int]:
        """Selected / rejected-by-filter / not-selected episode counts for ``n_keep``."""
        n_selected = min(max(int(n_keep), 0), self.n_ranked)
        n_filtered = int(self.filtered.sum())
        return {
            "selected": n_selected,
            "filtered": n_filtered,
            "not_selected": self.rank.size - n_selected - n_filtered,
        }


def verdict_colors(verdicts: NDArray[np.str_]) -> NDArray[np.uint8]:
    """RGB per episode from its verdict, shape (n_episodes, 3)."""
    table = np.array([_VERDICT_RGB[v] for v in ("FAIL", "PASS", "WARN")], dtype=np.uint8)
    return table[np.searchsorted(["FAIL", "PASS", "WARN"], verdicts)]


def metric_colors(values: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Viridis RGB per episode from a metric (min → purple, max → yellow; NaN → grey), (n, 3)."""
    values = np.asarray(values, dtype=np.float64)
    out = np.full((values.size, 3), 110, dtype=np.uint8)
    finite = np.isfinite(values)
    if not finite.any():
        return out
    low, high = values[finite].min(), values[finite].max()
    unit = np.full(int(finite.sum()), 0.5) if high == low else (values[finite] - low) / (high - low)
    stops = np.linspace(0.0, 1.0, len(_VIRIDIS))
    rgb = np.column_stack([np.interp(unit, stops, _VIRIDIS[:, c]) for c in range(3)])
    out[finite] = np.round(rgb).astype(np.uint8)
    return out
