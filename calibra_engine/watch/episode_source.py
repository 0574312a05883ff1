"""The base of every watched episode source: what one read yields, and the polling contract.

:mod:`calibra_engine.watch.sources` (HDF5, MCAP, :func:`make_source`) and
:mod:`calibra_engine.watch.lerobot_source` (LeRobot) both build on it; neither imports the
other's classes back.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import CalibraError
from calibra_engine.formats.paths import relative_name, walk_files
from calibra_engine.watch.completeness import FileGate, file_signature

__all__ = ["READ_ERRORS", "EpisodeRead", "EpisodeSource", "Progress", "read_json_object"]

Progress = Callable[[int, int], None] | None
# what reading one half-written or malformed file can raise: reported, never fatal
READ_ERRORS = (CalibraError, OSError, ValueError, KeyError)


@dataclass(frozen=True)
class EpisodeRead:
    """One episode read from disk.

    Attributes
    ----------
    source : str
        File holding its rows, relative to the watched root (POSIX form).
    batch : EpisodeBatch
        Exactly one episode.
    saved_at_s : float
        The file's mtime (seconds since the epoch): when the recorder last wrote it.
    """

    source: str
    batch: EpisodeBatch
    saved_at_s: float


class EpisodeSource:
    """Base class: ``poll()`` yields the episodes that became readable since the last call."""

    def __init__(
        self,
        root: Path,
        gate: FileGate,
        *,
        action_key: str | None = None,
        state_key: str | None = None,
    ) -> None:
        self.root, self.gate = root, gate
        self.action_key, self.state_key = action_key, state_key

    def poll(self, progress: Progress = None) -> Iterator[EpisodeRead]:
        """Episodes newly complete on disk (``progress(n_files_done, n_files)`` per file)."""
        raise NotImplementedError

    def _rel(self, path: Path) -> str:
        return relative_name(path, self.root)

    def _reads(self, file: Path, batch: EpisodeBatch) -> Iterator[EpisodeRead]:
        signature = file_signature(file)
        saved_at_s = 0.0 if signature is None else signature.mtime_ns / 1e9
        for position in range(batch.n_episodes):
            one = batch.select([position]) if batch.n_episodes > 1 else batch
            yield EpisodeRead(self._rel(file), replace(one, warnings=()), saved_at_s)

    def _files(self, suffixes: tuple[str, ...], start: Path | None = None) -> list[Path]:
        start = self.root if start is None else start
        if not start.is_dir():
            return []
        return [f for f in walk_files(start, root=self.root) if f.suffix.lower() in suffixes]

    def _failed(self, file: Path, err: Exception) -> None:
        if file_signature(file) is None:
            self.gate.forget(file)  # deleted or renamed while being read: not an error
            return
        self.gate.fail(file, f"skipped {self._rel(file)}: {err}")


def read_json_object(path: Path) -> dict | None:
    """A JSON object file, or None while it is missing or half-written."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None
