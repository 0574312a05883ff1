"""File completeness: a file is read only once its size and mtime are stable and it parses.

A recorder writes an episode file over time (row groups, HDF5 datasets, MCAP chunks). Reading
it half-way gives wrong metrics or a crash, so :class:`FileGate` admits a file only when

1. its ``(size, mtime_ns)`` signature has not changed for ``debounce_s`` seconds on an
   injected clock, or the file was closed after its last write (inotify ``IN_CLOSE_WRITE``,
   reported by the observer through :meth:`FileGate.mark_closed`), and
2. it parses as its kind: a parquet footer (``pyarrow.parquet.ParquetFile``), an HDF5 file
   that opens read-only (HDF5's file lock fails while a writer holds the file), an MCAP file
   with its header and footer magic and a readable summary section.

A stable file that still does not parse after ``corrupt_after_s`` is reported once (file and
reason) and skipped until its signature changes. ``patient`` files (a LeRobot v3.0 data file
that the recorder finalizes only at the end of the session) are never called corrupt.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from calibra_engine.formats.paths import relative_name

__all__ = ["FileGate", "FileSignature", "check_readable", "file_signature"]

FILE_KINDS = ("parquet", "hdf5", "mcap")
_MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class FileSignature:
    """What changes when a file is written: its size in bytes and its mtime in ns."""

    size: int
    mtime_ns: int


def file_signature(path: str | os.PathLike[str]) -> FileSignature | None:
    """The file's current signature, or None when it does not exist (deleted or renamed)."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return None
    return FileSignature(int(info.st_size), int(info.st_mtime_ns))


def _check_parquet(path: Path) -> None:
    import pyarrow.parquet as pq

    with pq.ParquetFile(path) as parquet:  # reads and validates the footer
        _ = parquet.metadata.num_rows


def _check_hdf5(path: Path) -> None:
    import h5py

    with h5py.File(path, "r") as h5:  # fails while a writer holds HDF5's file lock
        _ = list(h5.keys())


def _check_mcap(path: Path) -> None:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        head = stream.read(len(_MCAP_MAGIC))
        stream.seek(-len(_MCAP_MAGIC), os.SEEK_END)
        tail = stream.read(len(_MCAP_MAGIC))
        if head != _MCAP_MAGIC or tail != _MCAP_MAGIC:
            raise ValueError("no MCAP footer magic yet (the recorder has not closed the file)")
        stream.seek(0)
        make_reader(stream).get_summary()


_CHECKS: dict[str, Callable[[Path], None]] = {
    "parquet": _check_parquet,
    "hdf5": _check_hdf5,
    "mcap": _check_mcap,
}


def check_readable(path: str | os.PathLike[str], kind: str) -> str | None:
    """None when ``path`` parses completely as ``kind``, else the reason it does not.

    Parameters
    ----------
    path : path-like
    kind : {"parquet", "hdf5", "mcap"}

    Returns
    -------
    str or None
        ``"permission denied"``, ``"vanished"`` (deleted or renamed meanwhile) or the parser's
        message.
    """
    check = _CHECKS[kind]
    try:
        check(Path(path))
    except FileNotFoundError:
        return "vanished"
    except PermissionError:
        return "permission denied"
    except Exception as err:  # any parser failure means "not readable yet"; reported
        return f"{type(err).__name__}: {err}"
    return None


@dataclass
class _Seen:
    signature: FileSignature
    since_s: float
    unreadable_since_s: float | None = None


class FileGate:
    """Admits a file once it is complete; reports a corrupt file once.

    Parameters
    ----------
    root : Path
        Watched directory; messages name files relative to it.
    debounce_s : float, default=0.3
        How long a signature must stay unchanged, in seconds of ``clock``.
    corrupt_after_s : float, default=2.0
        How long a stable file may stay unparseable before it is reported as corrupt.
    clock : callable returning seconds, default=time.monotonic
        Injected in tests.
    report : callable(str), optional
        Receives one message per corrupt, unreadable or vanished file.
    """

    def __init__(
        self,
        root: Path,
        *,
        debounce_s: float = 0.3,
        corrupt_after_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        report: Callable[[str], None] | None = None,
    ) -> None:
        self.root = Path(root)
        self.debounce_s = float(debounce_s)
        self.corrupt_after_s = float(corrupt_after_s)
        self.clock = clock
        self.report = report or (lambda message: None)
        self._seen: dict[Path, _Seen] = {}
        self._closed: dict[Path, FileSignature] = {}
        self._failed: dict[Path, FileSignature] = {}
        self._waiting: set[Path] = set()
        self._last_seen: dict[Path, tuple[FileSignature, float]] = {}  # observed, not pending

    def mark_closed(self, path: str | os.PathLike[str]) -> None:
        """Record that a writer closed ``path`` (its current signature is final)."""
        signature = file_signature(path)
        if signature is not None:
            self._closed[Path(path)] = signature

    def is_failed(self, path: Path) -> bool:
        """True when ``path`` was reported corrupt and has not changed since."""
        return path in self._failed and self._failed[path] == file_signature(path)

    def _observe(self, path: Path, signature: FileSignature, now: float) -> _Seen:
        seen = self._seen.get(path)
        if seen is None or seen.signature != signature:
            seen = self._seen[path] = _Seen(signature, now)
        return seen

    def observe(self, path: Path) -> None:
        """Start (or continue) the debounce window of ``path`` without parsing it."""
        signature = file_signature(path)
        if signature is not None and path in self._seen:
            self._observe(path, signature, self.clock())
        elif signature is not None:
            self._last_seen[path] = (signature, self.clock())

    def ready(self, path: Path, kind: str, *, patient: bool = False) -> bool:
        """True when ``path`` is stable and parses as ``kind`` (see module docstring)."""
        signature = file_signature(path)
        if signature is None:
            self.forget(path)
            return False
        if self._failed.get(path) == signature:
            return False
        now = self.clock()
        earlier = self._last_seen.pop(path, None)
        if path not in self._seen and earlier is not None and earlier[0] == signature:
            self._seen[path] = _Seen(signature, earlier[1])
        seen = self._observe(path, signature, now)
        closed = self._closed.get(path) == signature
        if not closed and now - seen.since_s < self.debounce_s:
            return False
        reason = check_readable(path, kind)
        if reason is None:
            seen.unreadable_since_s = None
            self._waiting.discard(path)
            return True
        return self._not_readable(path, seen, reason, now, patient=patient)

    def _not_readable(
        self, path: Path, seen: _Seen, reason: str, now: float, *, patient: bool
    ) -> bool:
        where = relative_name(path, self.root)
        if reason == "vanished":
            self.forget(path)
            return False
        if reason == "permission denied":
            self._failed[path] = seen.signature
            self.report(f"cannot read {where}: permission denied; skipped")
            return False
        if seen.unreadable_since_s is None:
            seen.unreadable_since_s = now
        if patient:
            if path not in self._waiting:
                self._waiting.add(path)
                self.report(f"waiting for the recorder to finalize {where} (not readable yet)")
            return False
        if now - seen.unreadable_since_s >= self.corrupt_after_s:
            self._failed[path] = seen.signature
            self.report(
                f"skipped {where}: expected a complete file; it has not parsed for "
                f"{now - seen.unreadable_since_s + self.debounce_s:.1f} s ({reason})"
            )
        return False

    def fail(self, path: Path, message: str) -> None:
        """Report ``message`` once and skip ``path`` until it changes."""
        signature = file_signature(path)
        if signature is not None:
            self._failed[path] = signature
        self.report(message)

    def forget(self, path: Path) -> None:
        """Drop everything known about ``path`` (deleted, renamed or consumed)."""
        for table in (self._seen, self._closed, self._failed, self._last_seen):
            table.pop(path, None)
        self._waiting.discard(path)

    @property
    def n_pending(self) -> int:
        """Files seen but not yet admitted, failed or forgotten."""
        return len(set(self._seen) - set(self._failed))

    def admitted(self, path: Path) -> None:
        """Stop tracking a file whose contents were consumed."""
        self._seen.pop(path, None)
        self._closed.pop(path, None)
