"""LeRobot episodes as they are recorded: v2.1 episode files and v3.0 announced episodes.

Reading reuses the LeRobot adapter's column conventions (key resolution, list / fixed-size
list columns, timestamps from ``frame_index / fps`` when absent, gripper extras) through
:mod:`calibra_engine.formats.lerobot.layout` and
:mod:`calibra_engine.formats.lerobot.arrow_columns`, so a watched episode is exactly what
``load_lerobot`` would give for it.
See :mod:`calibra_engine.watch.sources` for the layouts.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from calibra_engine.batch import EpisodeBatch
from calibra_engine.formats.lerobot.arrow_columns import (
    Keys,
    Part,
    column_matrix,
    column_vector,
    concat_parts,
    schema_names,
)
from calibra_engine.formats.lerobot.layout import (
    CHUNK_FILE,
    EPISODE_FILE,
    assemble,
    read_part,
    resolve_keys,
)
from calibra_engine.watch.completeness import file_signature
from calibra_engine.watch.sources import (
    _READ_ERRORS,
    EpisodeRead,
    EpisodeSource,
    Progress,
    read_json_object,
)

__all__ = ["LeRobotEpisodes"]

_DEFAULT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
_INDEX_COLUMNS = ("episode_index", "length", "data/chunk_index", "data/file_index")


class LeRobotEpisodes(EpisodeSource):
    """Episodes of a LeRobot v2.1 or v3.0 dataset being recorded (see module docstring)."""

    def __init__(self, root: Path, gate: Any, **keys: str | None) -> None:
        super().__init__(root, gate, **keys)
        self._info: dict[str, Any] | None = None
        self._keys: Keys | None = None
        self._done: set[int] = set()
        self._done_files: set[Path] = set()
        self._announced: dict[int, tuple[Path, int | None]] = {}
        self._consumed: dict[Path, object] = {}
        self._attempted: dict[Path, tuple[object, int]] = {}

    @property
    def layout(self) -> str:
        """``v3.0`` or ``v2.1`` (from ``codebase_version``, else from the data files)."""
        version = str((self._info or {}).get("codebase_version", ""))
        if version.startswith("v3") or any(self._files((".parquet",), self.root / "meta")):
            return "v3.0"
        return "v2.1"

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

    def _resolve(self, file: Path) -> Keys:
        if self._keys is None:
            names = schema_names(file, self.root)
            self._keys = resolve_keys(
                names, file, self.root, action_key=self.action_key, state_key=self.state_key
            )
        return self._keys

    def _batch(self, parts: list[Part]) -> EpisodeBatch:
        columns = concat_parts(parts, self._keys)
        return assemble(self.root, self._info or {}, self.layout, self._keys, columns, [])

    # -- v2.1: a complete episode_XXXXXX.parquet is one episode ---------------------------------
    def _poll_v21(self, progress: Progress) -> Iterator[EpisodeRead]:
        files = [
            f
            for f in self._files((".parquet",), self.root / "data")
            if EPISODE_FILE.fullmatch(f.name)
        ]
        for n_done, file in enumerate(files, start=1):
            if file not in self._done_files and self.gate.ready(file, "parquet"):
                yield from self._read_v21(file)
            if progress is not None:
                progress(n_done, len(files))

    def _read_v21(self, file: Path) -> Iterator[EpisodeRead]:
        try:
            keys = self._resolve(file)
            part = read_part(file, keys=keys, root=self.root, layout="v2.1", warnings=[])
            batch = self._batch([part])
        except _READ_ERRORS as err:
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
        data_files = [
            f
            for f in self._files((".parquet",), self.root / "data")
            if CHUNK_FILE.fullmatch(f.name)
        ]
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
        import pyarrow.parquet as pq

        try:
            names = pq.read_schema(file).names
            table = pq.read_table(file, columns=[c for c in _INDEX_COLUMNS if c in names])
        except _READ_ERRORS as err:
            self._failed(file, err)
            return
        self._consumed[file] = file_signature(file)
        self.gate.admitted(file)
        columns = {name: table.column(name).to_numpy() for name in table.column_names}
        template = str((self._info or {}).get("data_path") or _DEFAULT_DATA_PATH)
        zeros = np.zeros(table.num_rows, dtype=np.int64)
        chunks = columns.get("data/chunk_index", zeros)
        file_numbers = columns.get("data/file_index", zeros)
        lengths = columns.get("length")
        for row, episode in enumerate(columns.get("episode_index", zeros).tolist()):
            path = template.format(chunk_index=int(chunks[row]), file_index=int(file_numbers[row]))
            length = None if lengths is None else int(lengths[row])
            self._announced[int(episode)] = (self.root / path, length)

    def _pending_by_file(self, data_files: list[Path], *, has_index: bool) -> dict[Path, dict]:
        if not has_index:  # no index: every episode of a readable data file
            return {f: {} for f in data_files}
        pending: dict[Path, dict[int, int | None]] = {}
        for episode, (path, length) in self._announced.items():
            if episode not in self._done:
                pending.setdefault(path, {})[episode] = length
        return pending

    def _read_v3(self, file: Path, wanted: dict[int, int | None]) -> Iterator[EpisodeRead]:
        import pyarrow.parquet as pq

        try:
            keys = self._resolve(file)
            columns = [keys.action, *([keys.state] if keys.state else []), *keys.optional]
            episodes = sorted(wanted) if wanted else None
            filters = [("episode_index", "in", episodes)] if episodes else None
            table = pq.read_table(file, columns=columns, filters=filters)
            table_rows = table.num_rows
            where = self._rel(file)
            vectors = {k: column_vector(table.column(k), key=k, where=where) for k in keys.optional}
            index = vectors.get("episode_index")
            if index is None or table_rows == 0:
                return
            counts = dict(zip(*np.unique(index, return_counts=True), strict=True))
            ready = [
                e for e, n in counts.items() if e not in self._done and _complete(e, n, wanted)
            ]
            if not ready:
                return
            action = column_matrix(table.column(keys.action), key=keys.action, where=where)
            state = None
            if keys.state:
                state = column_matrix(table.column(keys.state), key=keys.state, where=where)
            part = Part(table_rows, where, action, state, vectors)
            batch = self._batch([part])
        except _READ_ERRORS as err:
            self._failed(file, err)
            return
        keep = np.flatnonzero(np.isin(batch.episode_index, ready))
        self._done.update(int(e) for e in ready)
        yield from self._reads(file, batch.select(keep))


def _complete(episode: int, n_rows: int, wanted: dict[int, int | None]) -> bool:
    """All of an announced episode's rows are present (or no index to say how many)."""
    length = wanted.get(int(episode)) if wanted else None
    return length is None or n_rows >= length
