"""File-system change notification: watchdog's inotify observer, or polling where events fail.

Events only wake the watch loop (and report which files a writer closed); what changed is
always re-derived from the directory itself, so a missed or coalesced event costs latency,
never an episode. Polling (watchdog's ``PollingObserver``) is used with ``poll=True``, for a
network file system (NFS, SMB/CIFS, sshfs ...: inotify does not see other hosts' writes), and
when the inotify observer cannot start (e.g. the inotify watch limit is reached).
"""

from __future__ import annotations

import os
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["ChangeFeed", "network_filesystem", "start_observer"]

NETWORK_FILESYSTEMS = frozenset(
    {"nfs", "nfs4", "cifs", "smb3", "smbfs", "fuse.sshfs", "9p", "afs", "ceph", "glusterfs"}
    | {"lustre", "fuse.s3fs", "fuse.rclone", "fuse.gcsfuse", "davfs"}
)


@dataclass
class ChangeFeed:
    """What the observer thread hands to the watch loop (thread-safe)."""

    wake: threading.Event = field(default_factory=threading.Event)
    closed: queue.SimpleQueue = field(default_factory=queue.SimpleQueue)

    def drain_closed(self) -> list[Path]:
        """Paths a writer closed since the last call."""
        paths = []
        while True:
            try:
                paths.append(self.closed.get_nowait())
            except queue.Empty:
                return paths


def network_filesystem(path: str | os.PathLike[str]) -> str | None:
    """The network file-system type ``path`` lives on (from /proc/mounts), else None."""
    try:
        mounts = Path("/proc/mounts").read_text().splitlines()
    except OSError:
        return None
    target = os.path.realpath(path)
    best, best_type = "", None
    for line in mounts:
        fields = line.split()
        if len(fields) < 3:
            continue
        mount_point = fields[1].replace("\\040", " ")
        inside = target == mount_point or target.startswith(mount_point.rstrip("/") + "/")
        if inside and len(mount_point) > len(best):
            best, best_type = mount_point, fields[2]
    return best_type if best_type in NETWORK_FILESYSTEMS else None


def _handler(feed: ChangeFeed, ignore: frozenset[str]) -> object:
    from watchdog.events import FileSystemEventHandler

    class _Wake(FileSystemEventHandler):
        def on_any_event(self, event: object) -> None:
            path = os.fsdecode(event.src_path)
            if path in ignore:
                return
            if event.event_type == "closed":
                feed.closed.put(Path(path))
            elif event.event_type == "moved":  # a recorder that writes to a temp name
                feed.closed.put(Path(os.fsdecode(event.dest_path)))
            feed.wake.set()

    return _Wake()


def start_observer(
    root: Path,
    feed: ChangeFeed,
    *,
    poll: bool = False,
    poll_interval_s: float = 1.0,
    ignore: tuple[Path, ...] = (),
) -> tuple[object, str]:
    """Start watching ``root`` recursively; returns the observer and how it watches.

    Returns
    -------
    observer : watchdog observer
        Call ``stop()`` and ``join()`` when done.
    mode : str
        ``"inotify"`` (or the platform's native observer) or ``"polling every 1 s (...)"``.
    """
    from watchdog.observers import Observer
    from watchdog.observers.polling import PollingObserver

    handler = _handler(
        feed, frozenset(os.path.realpath(p) for p in ignore) | {str(p) for p in ignore}
    )
    reason = "--poll" if poll else None
    network = None if poll else network_filesystem(root)
    if network:
        reason = f"{network} is a network file system"
    if reason is None:
        observer = Observer()
        try:
            observer.schedule(handler, str(root), recursive=True)
            observer.start()
            return observer, "inotify"
        except OSError as err:
            reason = f"file events unavailable: {err.strerror or err}"
    observer = PollingObserver(timeout=poll_interval_s)
    observer.schedule(handler, str(root), recursive=True)
    observer.start()
    return observer, f"polling every {poll_interval_s:g} s ({reason})"
