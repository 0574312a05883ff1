"""Recently opened datasets, kept in ``$CALIBRA_HOME/inspector_recent.json`` (newest first)."""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["RecentDatasets"]

MAX_RECENT = 10


class RecentDatasets:
    """A small most-recently-used list of dataset paths.

    Parameters
    ----------
    path : Path or None, default=None
        The JSON file; ``$CALIBRA_HOME/inspector_recent.json`` (``~/.calibra``) when None.
        A missing or unreadable file is an empty list; failing to write it is not an error
        (the inspector works without history).
    """

    def __init__(self, path: Path | None = None) -> None:
        home = Path(os.environ.get("CALIBRA_HOME") or Path.home() / ".calibra")
        self.path = path or home / "inspector_recent.json"

    def load(self) -> list[str]:
        """Paths, newest first."""
        try:
            entries = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return []
        if not isinstance(entries, list):
            return []
        return [e for e in entries if isinstance(e, str)][:MAX_RECENT]

    def add(self, dataset_path: str) -> list[str]:
        """Put ``dataset_path`` (absolute) first; returns the new list."""
        resolved = str(Path(dataset_path).resolve())
        entries = [resolved] + [e for e in self.load() if e != resolved]
        entries = entries[:MAX_RECENT]
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(entries, indent=1))
            tmp.replace(self.path)
        except OSError:
            pass  # history is a convenience; an unwritable home must not stop the inspector
        return entries
