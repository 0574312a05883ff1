"""The watch log: one JSON line per scored episode, safe to tail, deduplicated across restarts.

Each record is written with a single ``write`` of one line and flushed at once, so a reader
tailing the file sees whole records, and a watcher killed at any moment leaves at most one
partial last line. On open, that partial line is cut off (it is the watcher's own output,
never an input file) and the keys of every complete record are loaded. The key of an
episode is ``(source file, episode_index, content hash)``: a restart re-reads the dataset,
skips keys already logged and logs the rest, so every episode appears exactly once; an
episode re-recorded under the same name has a new hash and is logged again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from calibra_engine.errors import CalibraError

__all__ = ["LOG_SCHEMA_VERSION", "EpisodeLog", "LogKey"]

LOG_SCHEMA_VERSION = "1.0"
LogKey = tuple[str, int, str]


def _repair(path: Path) -> None:
    """Cut a partial last line (a write interrupted by a kill) off the log."""
    with open(path, "rb+") as handle:
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        if size == 0:
            return
        handle.seek(max(0, size - 1))
        if handle.read(1) == b"\n":
            return
        position = size
        while position > 0:
            step = min(65536, position)
            handle.seek(position - step)
            block = handle.read(step)
            newline = block.rfind(b"\n")
            if newline >= 0:
                handle.truncate(position - step + newline + 1)
                return
            position -= step
        handle.truncate(0)


class EpisodeLog:
    """Append-only JSONL log of scored episodes.

    Parameters
    ----------
    path : path-like
        The log file; created (with its directory) when missing.

    Raises
    ------
    CalibraError
        The file cannot be opened for appending.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.keys: set[LogKey] = set()
        self.n_bad_lines = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                _repair(self.path)
                self._load()
            self._handle = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open
        except OSError as err:
            raise CalibraError(
                f"cannot open the watch log {self.path} for appending: {err.strerror}"
            ) from err

    def _load(self) -> None:
        with open(self.path, encoding="utf-8", errors="replace") as lines:
            for line in lines:
                try:
                    record = json.loads(line)
                    self.keys.add(self.key_of(record))
                except (ValueError, KeyError, TypeError):
                    self.n_bad_lines += 1  # a line we did not write; kept, not used

    @staticmethod
    def key_of(record: dict[str, Any]) -> LogKey:
        """The restart key of a record."""
        return (str(record["source"]), int(record["episode_index"]), str(record["content_hash"]))

    def __contains__(self, key: object) -> bool:
        return key in self.keys

    def append(self, record: dict[str, Any]) -> None:
        """Write ``record`` as one line and flush it (no-op for a key already logged)."""
        key = self.key_of(record)
        if key in self.keys:
            return
        line = json.dumps({"schema_version": LOG_SCHEMA_VERSION, **record}, allow_nan=False)
        self._handle.write(line + "\n")
        self._handle.flush()
        self.keys.add(key)

    def close(self) -> None:
        """Close the file."""
        self._handle.close()

    def __enter__(self) -> EpisodeLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
