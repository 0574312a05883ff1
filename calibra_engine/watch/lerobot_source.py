"""LeRobot episodes as they are recorded: v2.1 episode files and v3.0 announced episodes.

This source decides when a file is ready (through the
:class:`~calibra_engine.watch.completeness.FileGate`) and what is new; the reading itself is
:class:`~calibra_engine.formats.lerobot.incremental.IncrementalReader`, the LeRobot adapter's,
so a watched episode is exactly what ``load_lerobot`` would give for it.
See :mod:`calibra_engine.watch.sources` for the layouts.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from calibra_engine.formats.lerobot.incremental import (
    IncrementalReader,
    dataset_layout,
    is_chunk_file,
    is_episode_file,
    read_announced_episodes,
)
from calibra_engine.watch.completeness import file_signature
from calibra_engine.watch.episode_source import (
    READ_ERRORS,
    EpisodeRead,
    EpisodeSource,
    Progress,
    read_json_object,
)

__all__ = ["LeRobotEpisodes"]


class LeRobotEpisodes(EpisodeSource):
    """Episodes of a LeRobot v2.1 or v3.0 dataset being recorded (see module docstring)."""

    def __init__(self, root: Path, gate: Any, **keys: str | None) -> None:
        super().__init__(root, gate, **keys)
        self._info: dict[str, Any] | None = None
        self._reader = IncrementalReader(root, action_key=self.action_key, state_key=self.state_key)
        self._done: set[int] = set()
        self._done_files: set[Path] = set()
        self._announced: dict[int, tuple[Path, int | None]] = {}
        self._consumed: dict[Path, object] = {}
        self._attempted: dict[Path, tuple[object, int]] = {}

    @property
    def layout(self) -> str:
        """``v3.0`` or ``v2.1`` (from ``codebase_version``, else from the data files)."""
        has_index = any(self._files((".parquet",), self.root / "meta"))
        return dataset_layout(self._info, has_episode_index=has_index)

    def poll(self, progress: Progress = None) -> Iterator[EpisodeRead]:
        """See :meth:`EpisodeSource.poll`."""
        info = read_json_object(self.root / "meta" / "info.json")
        if info is None and self._info is None:
            return  # meta/info.json not written yet
        self._info = info or self._info
        if self.layout == "v2.1":
            yield from self._poll_v21(progress)
        else:
            yield from self._poll_v3(progress)

    # -- v2.1: a complete episode_XXXXXX.parquet is one episode ---------------------------------
    def _poll_v21(self, progress: Progress) -> Iterator[EpisodeRead]:
        files = [f for f in self._files((".parquet",), self.root / "data") if is_episode_file(f)]
        for n_done, file in enumerate(files, start=1):
            if file not in self._done_files and self.gate.ready(file, "parquet"):
                yield from self._read_v21(file)
            if progress is not None:
                progress(n_done, len(files))

    def _read_v21(self, file: Path) -> Iterator[EpisodeRead]:
        try:
            batch = self._reader.read_episode_file(file, info=self._info or {})
        except READ_ERRORS as err:
            self._failed(file, err)
            return
        self._done_files.add(file)
        self.gate.admitted(file)
        yield from self._reads(file, batch)

    # -- v3.0: episodes announced by meta/episodes, rows in shared data files ------------------
    def _poll_v3(self, progress: Progress) -> Iterator[EpisodeRead]:
        index_files = self._files((".parquet",), self.root / "meta" / "episodes")
        for file in index_files:
            if self._consumed.get(file) != file_signature(file) and self.gate.ready(
                file, "parquet", patient=True
            ):
                self._read_index(file)
        data_files = [f for f in self._files((".parquet",), self.root / "data") if is_chunk_file(f)]
        pending = self._pending_by_file(data_files, has_index=bool(index_files))
        for n_done, file in enumerate(data_files, start=1):
            wanted = pending.get(file)
            attempt = (file_signature(file), len(wanted or ()))
            if wanted is not None and self._attempted.get(file) != attempt:
                if self.gate.ready(file, "parquet", patient=True):
                    self._attempted[file] = attempt
                    self.gate.admitted(file)
                    yield from self._read_v3(file, wanted)
            else:
                self.gate.observe(file)  # nothing announced in it yet: only start the debounce
            if progress is not None:
                progress(n_done, len(data_files))

    def _read_index(self, file: Path) -> None:
        try:
            announced = read_announced_episodes(file, root=self.root, info=self._info)
        except READ_ERRORS as err:
            self._failed(file, err)
            return
        self._consumed[file] = file_signature(file)
        self.gate.admitted(file)
        self._announced.update(announced)

    def _pending_by_file(self, data_files: list[Path], *, has_index: bool) -> dict[Path, dict]:
        if not has_index:  # no index: every episode of a readable data file
            return {f: {} for f in data_files}
        pending: dict[Path, dict[int, int | None]] = {}
        for episode, (path, length) in self._announced.items():
            if episode not in self._done:
                pending.setdefault(path, {})[episode] = length
        return pending

    def _read_v3(self, file: Path, wanted: dict[int, int | None]) -> Iterator[EpisodeRead]:
        try:
            batch = self._reader.read_episodes(
                file, wanted, info=self._info or {}, exclude=self._done
            )
        except READ_ERRORS as err:
            self._failed(file, err)
            return
        if batch is None:
            return
        self._done.update(int(e) for e in batch.episode_index)
        yield from self._reads(file, batch)
