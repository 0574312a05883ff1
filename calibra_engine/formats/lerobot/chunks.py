"""LeRobot datasets read in bounded, episode-aligned chunks (for larger-than-memory audits).

:func:`plan_lerobot` reads only parquet footers and, for v3.0, the ``episode_index`` column,
and returns a picklable :class:`LeRobotChunks` that knows every episode's row range. Its
``read_range`` / ``read_positions`` then decode just the row groups holding the requested
episodes (images and videos are never read), so each chunk is an ordinary ``EpisodeBatch``
equal to the same episodes of :func:`~calibra_engine.formats.lerobot.read.load_lerobot`.

Streaming needs each episode's rows to be contiguous and episodes in increasing
``episode_index`` order across the sorted data files (how LeRobot writes them); rows out of
``frame_index`` order inside an episode are sorted, as the in-memory loader does.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch
from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.lerobot.arrow_columns import (
    Keys,
    column_vector,
    schema_names,
)
from calibra_engine.formats.lerobot.layout import (
    action_state,
    batch_from_rows,
    data_files,
    read_info,
    resolve_keys,
)
from calibra_engine.formats.lerobot.meta_checks import check_episode_meta, check_totals
from calibra_engine.formats.paths import relative_name, require_exists

__all__ = ["LeRobotChunks", "plan_lerobot"]

_CACHED_ROW_GROUPS = 2  # decoded row groups kept per reader (a chunk edge re-uses one)


@dataclass(frozen=True)
class LeRobotChunks:
    """Where every episode of a LeRobot dataset lives; reads chunks of whole episodes.

    Attributes
    ----------
    root : str
        Dataset root.
    layout : {"v2.1", "v3.0"}
    files : tuple of str
        Data files relative to ``root``, in reading order.
    group_starts : ndarray of shape (n_row_groups + 1,), int64
        Global row where each row group (over all files, in order) starts.
    group_file, group_number : ndarray of shape (n_row_groups,), int64
        Its file (index into ``files``) and row-group number inside that file.
    episode_offsets : ndarray of shape (n_episodes + 1,), int64
        Global row (over the concatenated files) where each episode starts.
    keys, info, warnings
        Resolved column names, ``meta/info.json``, plan-time warnings.
    control : str or None
        ``DatasetSource.control`` of every chunk (LeRobot declares none; ``--control``).
    episode_task_index : ndarray of shape (n_episodes,), int64, or None
        ``task_index`` of each episode's first row (as the loader reads it); None when the
        files have no such column.
    """

    root: str
    layout: str
    files: tuple[str, ...]
    group_starts: NDArray[np.int64]
    group_file: NDArray[np.int64]
    group_number: NDArray[np.int64]
    episode_offsets: NDArray[np.int64]
    keys: Keys
    info: dict[str, Any]
    warnings: tuple[str, ...] = ()
    control: str | None = None
    episode_task_index: NDArray[np.int64] | None = None
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def episode_lengths(self) -> NDArray[np.int64]:
        """Steps per episode, shape (n_episodes,)."""
        return np.diff(self.episode_offsets)

    @property
    def source(self) -> DatasetSource:
        """The ``DatasetSource`` of every chunk."""
        version = str(self.info.get("codebase_version") or "")
        return DatasetSource("lerobot", self.root, version, self.control)

    def __getstate__(self) -> dict[str, Any]:  # decoded row groups stay in their process
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def read_range(self, start: int, stop: int) -> EpisodeBatch:
        """Episodes at positions ``start..stop-1`` as one batch."""
        rows = [(int(self.episode_offsets[start]), int(self.episode_offsets[stop]))]
        return self._read(rows, self.episode_lengths[start:stop])

    def read_positions(self, positions: Sequence[int] | NDArray[np.integer]) -> EpisodeBatch:
        """Episodes at the increasing ``positions`` as one batch (for a reference sample)."""
        positions = np.asarray(positions, dtype=np.int64)
        starts, stops = self.episode_offsets[positions], self.episode_offsets[positions + 1]
        return self._read(list(zip(starts.tolist(), stops.tolist(), strict=True)), stops - starts)

    def final_warnings(self, episode_index: NDArray[np.int64], lengths: NDArray) -> list[str]:
        """Metadata cross-checks of the in-memory loader, on the streamed episode table."""
        lengths = np.asarray(lengths, dtype=np.int64)
        messages = check_totals(self.info, int(episode_index.size), int(lengths.sum()))
        return messages + check_episode_meta(Path(self.root), self.layout, episode_index, lengths)

    # -- reading ------------------------------------------------------------------------------
    def _row_group(self, file_number: int, group: int) -> Any:
        import pyarrow as pa
        import pyarrow.parquet as pq

        key = (file_number, group)
        if key not in self._cache:
            path = Path(self.root) / self.files[file_number]
            try:
                with pq.ParquetFile(path) as parquet:
                    table = parquet.read_row_group(group, columns=_wanted(self.keys))
            except (pa.ArrowException, OSError) as err:
                raise DatasetError(
                    f"cannot read row group {group} of {self.files[file_number]}: {err}; "
                    "expected a complete parquet file",
                    path=path,
                ) from err
            while len(self._cache) >= _CACHED_ROW_GROUPS:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = table
        return self._cache[key]

    def _pieces(self, start: int, stop: int) -> list[tuple[int, Any]]:
        """(file number, table slice) covering global rows ``start..stop-1``."""
        first = int(np.searchsorted(self.group_starts, start, side="right")) - 1
        last = int(np.searchsorted(self.group_starts, stop, side="left"))
        pieces = []
        for group in range(first, last):
            group_start = int(self.group_starts[group])
            low, high = max(start, group_start), min(stop, int(self.group_starts[group + 1]))
            if low < high:
                number = int(self.group_file[group])
                table = self._row_group(number, int(self.group_number[group]))
                pieces.append((number, table.slice(low - group_start, high - low)))
        return pieces

    def _read(self, row_ranges: list[tuple[int, int]], lengths: NDArray) -> EpisodeBatch:
        import pyarrow as pa

        pa.default_memory_pool().release_unused()  # return the last chunk's freed buffers
        pieces = [piece for start, stop in row_ranges for piece in self._pieces(start, stop)]
        names = [self.files[pieces[0][0]], self.files[pieces[-1][0]]]
        where = names[0] if names[0] == names[1] else f"{names[0]} .. {names[1]}"
        table = pa.concat_tables([piece for _, piece in pieces])
        keys = self.keys
        vectors = {k: column_vector(table.column(k), key=k, where=where) for k in keys.optional}
        if "episode_index" not in vectors:  # v2.1 without the column: one episode per file
            vectors["episode_index"] = np.concatenate(
                [np.full(p.num_rows, _file_episode(self.files[n]), np.int64) for n, p in pieces]
            )
        action, state = action_state(table, keys, where=where, episodes=vectors["episode_index"])
        return self._assemble(action, state, vectors, expected=lengths, where=where)

    def _assemble(
        self,
        action: NDArray,
        state: NDArray | None,
        vectors: dict[str, NDArray],
        *,
        expected: NDArray,
        where: str,
    ) -> EpisodeBatch:
        planned = np.asarray(expected)

        def check_contiguous(_: NDArray[np.int64], lengths: NDArray[np.int64]) -> None:
            if not np.array_equal(lengths, planned):
                raise DatasetError(
                    f"episodes in {where} are not contiguous runs of rows: expected "
                    f"{planned.size} episodes of {planned[:5].tolist()}... steps, found runs "
                    f"of {lengths[:5].tolist()}...; audit without --max-memory",
                    path=self.root,
                )

        return batch_from_rows(
            action,
            state,
            vectors,
            info=self.info,
            keys=self.keys,
            source=self.source,
            warnings=[],
            metadata_warnings=False,
            check_episodes=check_contiguous,
        )


def _wanted(keys: Keys) -> list[str]:
    return [keys.action, *([keys.state] if keys.state else []), *keys.optional]


def _file_episode(name: str) -> int:
    return int(Path(name).stem.split("_")[-1])


def _footers(root: Path, files: list[Path], keys: Keys) -> list[tuple[int, ...]]:
    """Rows per row group of every file; checks each has the columns of the first."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    wanted, groups = _wanted(keys), []
    for file in files:
        where = relative_name(file, root)
        try:
            with pq.ParquetFile(file) as parquet:
                names = parquet.schema_arrow.names
                meta = parquet.metadata
                groups.append(tuple(meta.row_group(g).num_rows for g in range(meta.num_row_groups)))
        except (pa.ArrowException, OSError) as err:
            raise DatasetError(
                f"cannot read {where}: {err}; expected a complete parquet file", path=file
            ) from err
        missing = [c for c in wanted if c not in names]
        if missing:
            raise SchemaError(
                f"expected columns {missing} (present in the first data file); missing in "
                f"{where}, which has {names}",
                path=file,
            )
    return groups


def _episode_runs(root: Path, files: list[Path], groups: list[tuple[int, ...]]) -> NDArray:
    """Global row offsets of the episodes, from the ``episode_index`` column alone (v3.0)."""
    import pyarrow.parquet as pq

    starts, values, row = [], [], 0
    previous = None
    for file, file_groups in zip(files, groups, strict=True):
        with pq.ParquetFile(file) as parquet:
            for group in range(len(file_groups)):
                column = parquet.read_row_group(group, columns=["episode_index"]).column(0)
                episodes = column_vector(
                    column, key="episode_index", where=relative_name(file, root)
                )
                if episodes.size == 0:
                    continue
                change = np.r_[
                    previous is None or episodes[0] != previous, episodes[1:] != episodes[:-1]
                ]
                starts.append(row + np.flatnonzero(change))
                values.append(episodes[change])
                previous, row = episodes[-1], row + episodes.size
    run_values = np.concatenate(values) if values else np.zeros(0, np.int64)
    if (np.diff(run_values) <= 0).any():
        bad = int(np.flatnonzero(np.diff(run_values) <= 0)[0])
        raise DatasetError(
            "streaming (--max-memory) needs every episode's rows contiguous and episodes in "
            f"increasing episode_index order across data/; found episode {int(run_values[bad + 1])}"
            f" after episode {int(run_values[bad])}; audit without --max-memory",
            path=root,
        )
    return np.r_[np.concatenate(starts) if starts else np.zeros(0, np.int64), row]


def _episode_tasks(
    root: Path, files: list[Path], keys: Keys, offsets: NDArray[np.int64]
) -> NDArray[np.int64] | None:
    """``task_index`` at every episode's first row, from that one int column; None without it."""
    import pyarrow.parquet as pq

    if "task_index" not in keys.optional:
        return None
    columns = []
    for file in files:
        with pq.ParquetFile(file) as parquet:
            column = parquet.read(columns=["task_index"]).column(0)
        columns.append(column_vector(column, key="task_index", where=relative_name(file, root)))
    rows = np.concatenate(columns) if columns else np.zeros(0, np.int64)
    return rows[offsets[:-1]].astype(np.int64)


def plan_lerobot(
    path: str | os.PathLike[str],
    *,
    action_key: str | None = None,
    state_key: str | None = None,
) -> LeRobotChunks:
    """Index a LeRobot v2.1/v3.0 dataset for chunked reading (footers, ``episode_index``, tasks).

    Parameters
    ----------
    path : path-like
        Dataset root (holding ``meta/info.json`` and ``data/``).
    action_key, state_key : str, optional
        As in :func:`~calibra_engine.formats.lerobot.read.load_lerobot`.

    Returns
    -------
    LeRobotChunks

    Raises
    ------
    DatasetError
        As ``load_lerobot``; also when episodes are not contiguous, increasing runs of rows.
    SchemaError
        A missing action column or a file lacking the first file's columns.
    EpisodeError
        A v2.1 episode file with zero rows.
    """
    root = require_exists(path)
    info = read_info(root)
    files, layout, warnings = data_files(root, info)
    keys = resolve_keys(
        schema_names(files[0], root), files[0], root, action_key=action_key, state_key=state_key
    )
    groups = _footers(root, files, keys)
    file_rows = np.array([sum(g) for g in groups], dtype=np.int64)
    if layout == "v2.1":
        empty = np.flatnonzero(file_rows == 0)
        if empty.size:
            where = relative_name(files[empty[0]], root)
            episode = _file_episode(files[empty[0]].name)
            raise EpisodeError(
                f"episode {episode} in {where} has 0 rows; every episode needs at least one step",
                episode_index=episode,
            )
        offsets = np.r_[0, np.cumsum(file_rows)].astype(np.int64)
    else:
        warnings += [
            f"{relative_name(f, root)} has 0 rows"
            for f, n in zip(files, file_rows, strict=True)
            if n == 0
        ]
        offsets = _episode_runs(root, files, groups)
    if offsets.size < 2:
        raise DatasetError(f"no steps: every data file under {root / 'data'} has 0 rows", path=root)
    group_rows = np.array([n for g in groups for n in g], dtype=np.int64)
    group_file = np.repeat(np.arange(len(groups)), [len(g) for g in groups]).astype(np.int64)
    return LeRobotChunks(
        root=str(root),
        layout=layout,
        files=tuple(relative_name(f, root) for f in files),
        group_starts=np.r_[0, np.cumsum(group_rows)].astype(np.int64),
        group_file=group_file,
        group_number=np.concatenate([np.arange(len(g)) for g in groups]).astype(np.int64),
        episode_offsets=offsets,
        keys=keys,
        info=info,
        warnings=tuple(warnings),
        episode_task_index=_episode_tasks(root, files, keys, offsets),
    )
