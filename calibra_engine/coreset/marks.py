"""Manual keep / drop marks: episodes a person forces into or out of the coreset.

Marks name episodes by their source episode index (what the audit and the inspector show).
A forced keep is selected first and counts against the retention budget; a forced drop is a
rejection with reason ``manual``. The inspector saves them (``$CALIBRA_HOME``), ``calibra
prune`` reads them with ``--keep-episodes`` / ``--drop-episodes`` (``3,5,10-12``) or
``--marks FILE``; the file is JSON ``{"keep": [...], "drop": [...]}`` (other keys ignored).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.atomic import write_text_atomic
from calibra_engine.errors import OptionError

__all__ = [
    "MANUAL_REASON",
    "MarkedOrder",
    "Marks",
    "load_marks",
    "parse_episode_list",
    "save_marks",
]

MANUAL_REASON = "manual: dropped by hand (inspector mark or --drop-episodes)"
MAX_RANGE = 10_000_000


@dataclass(frozen=True)
class Marks:
    """Forced keeps and drops, as source episode indices.

    Raises
    ------
    OptionError
        An episode is both kept and dropped.
    """

    keep: frozenset[int] = frozenset()
    drop: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        both = self.keep & self.drop
        if both:
            raise OptionError(
                f"episodes marked both keep and drop: {_ranges(sorted(both))}; mark each once"
            )

    def __bool__(self) -> bool:
        return bool(self.keep or self.drop)

    def mark(self, episode_index: int, mark: str | None) -> Marks:
        """A copy with ``episode_index`` marked ``"keep"``, ``"drop"`` or unmarked (None)."""
        if mark not in ("keep", "drop", None):
            raise OptionError(f"a mark is 'keep', 'drop' or None; found {mark!r}")
        episode = int(episode_index)
        keep, drop = self.keep - {episode}, self.drop - {episode}
        if mark == "keep":
            keep |= {episode}
        elif mark == "drop":
            drop |= {episode}
        return Marks(keep, drop)

    def of(self, episode_index: int) -> str | None:
        """``"keep"``, ``"drop"`` or None for one episode."""
        if episode_index in self.keep:
            return "keep"
        return "drop" if episode_index in self.drop else None

    def to_dict(self) -> dict[str, list[int]]:
        """JSON form: sorted lists."""
        return {"keep": sorted(self.keep), "drop": sorted(self.drop)}

    def merged(self, other: Marks) -> Marks:
        """Both sets of marks (a conflict between them is an OptionError)."""
        return Marks(self.keep | other.keep, self.drop | other.drop)


@dataclass(frozen=True)
class MarkedOrder:
    """A plan's order with manual marks applied (see :meth:`CoresetPlan.marked_order`).

    Attributes
    ----------
    order : ndarray of int64
        Forced keeps, then the plan's order without marked or rejected episodes.
    filtered : dict of int to str
        Rejections, manual drops included.
    manual_keep, manual_drop : ndarray of int64
        Marked positions, ascending.
    n_available : int
        Episodes any budget can select (forced keeps plus the other eligible ones).
    """

    order: NDArray[np.int64]
    filtered: dict[int, str]
    manual_keep: NDArray[np.int64]
    manual_drop: NDArray[np.int64]
    n_available: int

    def n_selected(self, n_requested: int) -> int:
        """Episodes selected for a budget: every forced keep, then the order up to the budget."""
        return min(max(int(n_requested), self.manual_keep.size), self.n_available)


def parse_episode_list(text: str, *, option: str = "--keep-episodes") -> frozenset[int]:
    """Episode indices from ``"3,5,10-12"`` (comma list of numbers and inclusive ranges).

    Raises
    ------
    OptionError
        An item that is not a number or a ``low-high`` range with low ≤ high (``option`` is
        named in the message).
    """
    out: set[int] = set()
    for item in (part.strip() for part in str(text).split(",")):
        if not item:
            continue
        low, sep, high = item.partition("-")
        try:
            first, last = int(low), int(high) if sep else int(low)
        except ValueError as err:
            raise OptionError(
                f"{option}: expected episode numbers or ranges like 3,5,10-12; found {item!r}"
            ) from err
        if first < 0 or last < first or last - first > MAX_RANGE:
            raise OptionError(f"{option}: range {item!r} must be low-high with 0 <= low <= high")
        out.update(range(first, last + 1))
    return frozenset(out)


def load_marks(path: str | Path) -> Marks:
    """Marks from a JSON file ``{"keep": [...], "drop": [...]}`` (as the inspector saves).

    Raises
    ------
    OptionError
        Missing or unreadable file, not JSON, or lists that are not episode numbers.
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise OptionError(f"cannot read the marks file {path}: {err}") from err
    if not isinstance(document, dict):
        raise OptionError(f"marks file {path}: expected a JSON object with 'keep' and 'drop'")
    return Marks(_episodes(document, "keep", path), _episodes(document, "drop", path))


def _episodes(document: dict, key: str, path: Path) -> frozenset[int]:
    values = document.get(key, [])
    if not isinstance(values, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values
    ):
        raise OptionError(f"marks file {path}: '{key}' must be a list of episode numbers >= 0")
    return frozenset(values)


def save_marks(marks: Marks, path: str | Path, *, dataset: str | None = None) -> Path:
    """Write ``marks`` as JSON, atomically (``dataset`` is recorded for people reading it)."""
    document = {"dataset": dataset, **marks.to_dict()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(path, json.dumps(document, indent=2) + "\n")


def _ranges(values: Iterable[int]) -> str:
    """``[1, 2, 3, 7]`` → ``"1-3,7"``."""
    values = sorted(values)
    parts: list[str] = []
    start = previous = None
    for value in values:
        if start is None:
            start = previous = value
        elif value == previous + 1:
            previous = value
        else:
            parts.append(f"{start}-{previous}" if previous != start else f"{start}")
            start = previous = value
    if start is not None:
        parts.append(f"{start}-{previous}" if previous != start else f"{start}")
    return ",".join(parts)
