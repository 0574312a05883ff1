"""Episode sources: what one episode is in each watched layout, and how to read only that one.

- LeRobot v2.1: one ``data/chunk-*/episode_*.parquet`` per episode; a complete file is one
  episode, read with the LeRobot adapter's column conventions.
- LeRobot v3.0: many episodes per ``data/chunk-*/file-*.parquet``; the recorder appends one
  row per episode to ``meta/episodes/chunk-*/file-*.parquet`` and finalizes a data file only
  at the end of the session (or rewrites it per episode). Episodes are scored as the index
  announces them, as soon as a readable data file holds all their rows (read with a row
  filter on ``episode_index``). Without an index, every episode of a readable data file counts.
- HDF5 (robomimic/robosuite): each file's ``demo_N`` groups; a file that changes is re-read
  and only demos not scored yet are new.
- MCAP: one ``.mcap`` file is one episode; ``episode_index`` is the last number in the file
  name (``episode_012.mcap`` -> 12), else the order in which files were scored.

A source never raises for one bad file: it reports the file and reason through the
:class:`~calibra_engine.watch.completeness.FileGate` and skips it until it changes.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.formats.paths import walk_files
from calibra_engine.watch.completeness import FileGate, file_signature
from calibra_engine.watch.episode_source import READ_ERRORS, EpisodeRead, EpisodeSource, Progress
from calibra_engine.watch.lerobot_source import LeRobotEpisodes

__all__ = ["detect_layout", "make_source"]

_NUMBER = re.compile(r"(\d+)")
_HDF5_SUFFIXES = (".hdf5", ".h5", ".hdf")


def detect_layout(root: Path, format: str = "auto") -> str | None:
    """``"lerobot"``, ``"hdf5"``, ``"mcap"``, or None while the directory holds no episode yet.

    Raises
    ------
    OptionError
        ``format`` is not auto, lerobot, hdf5 or mcap.
    """
    if format not in ("auto", "lerobot", "hdf5", "mcap"):
        raise OptionError(
            f"watch format must be one of auto, lerobot, hdf5, mcap; found {format!r}"
        )
    if format != "auto":
        return format
    if (root / "meta" / "info.json").is_file():
        return "lerobot"
    for file in walk_files(root, max_depth=3):
        if file.suffix.lower() in _HDF5_SUFFIXES:
            return "hdf5"
        if file.suffix.lower() == ".mcap":
            return "mcap"
    return None


class _FileEpisodes(EpisodeSource):
    """Sources where one file is read once when complete (MCAP; HDF5 re-reads changed files)."""

    kind = "mcap"
    suffixes: tuple[str, ...] = (".mcap",)

    def __init__(self, root: Path, gate: FileGate, **keys: str | None) -> None:
        super().__init__(root, gate, **keys)
        self._consumed: dict[Path, object] = {}
        self._done: dict[Path, set[int]] = {}
        self._n_files_read = 0

    def poll(self, progress: Progress = None) -> Iterator[EpisodeRead]:
        """See :meth:`EpisodeSource.poll`."""
        files = self._files(self.suffixes)
        for n_done, file in enumerate(files, start=1):
            if self._consumed.get(file) != file_signature(file) and self.gate.ready(
                file, self.kind
            ):
                yield from self._read(file)
            if progress is not None:
                progress(n_done, len(files))

    def _read(self, file: Path) -> Iterator[EpisodeRead]:
        signature = file_signature(file)
        try:
            batch = self._load(file)
        except READ_ERRORS as err:
            self._failed(file, err)
            return
        self._consumed[file] = signature
        self.gate.admitted(file)
        done = self._done.setdefault(file, set())
        new = [p for p, e in enumerate(batch.episode_index.tolist()) if e not in done]
        done.update(int(e) for e in batch.episode_index[new])
        if new:
            yield from self._reads(file, batch.select(new))

    def _load(self, file: Path) -> EpisodeBatch:
        from calibra_engine.formats.mcap import load_mcap

        batch = load_mcap(file, action_key=self.action_key, state_key=self.state_key)
        numbers = _NUMBER.findall(file.stem)
        index = int(numbers[-1]) if numbers else self._n_files_read
        self._n_files_read += 1
        return replace(batch, episode_index=np.array([index], dtype=np.int64))


class _Hdf5Episodes(_FileEpisodes):
    kind = "hdf5"
    suffixes = _HDF5_SUFFIXES

    def _load(self, file: Path) -> EpisodeBatch:
        from calibra_engine.formats.hdf5 import load_hdf5

        return load_hdf5(file, action_key=self.action_key, state_key=self.state_key)


def make_source(
    root: Path,
    layout: str,
    gate: FileGate,
    *,
    action_key: str | None = None,
    state_key: str | None = None,
) -> EpisodeSource:
    """The :class:`EpisodeSource` for ``layout`` (from :func:`detect_layout`)."""
    classes = {"lerobot": LeRobotEpisodes, "hdf5": _Hdf5Episodes, "mcap": _FileEpisodes}
    return classes[layout](root, gate, action_key=action_key, state_key=state_key)
