"""Incremental reads of a LeRobot dataset being recorded: one episode file, or some episodes.

Watch mode (:mod:`calibra_engine.watch.lerobot_source`) decides *when* a file is ready; this
module reads it with the adapter's column conventions (key resolution, list / fixed-size
list columns, timestamps from ``frame_index / fps`` when absent, gripper extras), so a
watched episode is exactly what :func:`~calibra_engine.formats.lerobot.read.load_lerobot`
gives for it.

- v2.1: a complete ``data/chunk-*/episode_*.parquet`` is one episode
  (:meth:`IncrementalReader.read_episode_file`).
- v3.0: the recorder appends one row per episode to ``meta/episodes/*.parquet``
  (:func:`read_announced_episodes`); :meth:`IncrementalReader.read_episodes` reads the rows
  of announced episodes from a shared data file with a row filter and keeps the complete ones.
"""

from __future__ import annotations

from collections.abc import Collection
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
from calibra_engine.formats.lerobot.write import V3_DATA_PATH
from calibra_engine.formats.paths import relative_name

__all__ = [
    "IncrementalReader",
    "dataset_layout",
    "is_chunk_file",
    "is_episode_file",
    "read_announced_episodes",
]

_INDEX_COLUMNS = ("episode_index", "length", "data/chunk_index", "data/file_index")


def is_episode_file(path: Path) -> bool:
    """A v2.1 per-episode data file name (``episode_000012.parquet``)."""
    return EPISODE_FILE.fullmatch(path.name) is not None


def is_chunk_file(path: Path) -> bool:
    """A v3.0 shared data file name (``file-000.parquet``)."""
    return CHUNK_FILE.fullmatch(path.name) is not None


def dataset_layout(info: dict[str, Any] | None, *, has_episode_index: bool) -> str:
    """``"v3.0"`` or ``"v2.1"``: from ``codebase_version``, else from ``meta/episodes/``."""
    version = str((info or {}).get("codebase_version", ""))
    return "v3.0" if version.startswith("v3") or has_episode_index else "v2.1"


def read_announced_episodes(
    file: Path, *, root: Path, info: dict[str, Any] | None
) -> dict[int, tuple[Path, int | None]]:
    """Episodes a v3.0 ``meta/episodes`` file announces: data file and length of each.

    Parameters
    ----------
    file : Path
        One ``meta/episodes/chunk-*/file-*.parquet``.
    root : Path
        Dataset root.
    info : dict, optional
        ``meta/info.json`` (for its ``data_path`` template).

    Returns
    -------
    dict of int to (Path, int or None)
        ``episode_index`` -> (data file, number of rows; None when the index has no length).
    """
    import pyarrow.parquet as pq

    names = pq.read_schema(file).names
    table = pq.read_table(file, columns=[c for c in _INDEX_COLUMNS if c in names])
    columns = {name: table.column(name).to_numpy() for name in table.column_names}
    template = str((info or {}).get("data_path") or V3_DATA_PATH)
    zeros = np.zeros(table.num_rows, dtype=np.int64)
    chunks = columns.get("data/chunk_index", zeros)
    file_numbers = columns.get("data/file_index", zeros)
    lengths = columns.get("length")
    announced = {}
    for row, episode in enumerate(columns.get("episode_index", zeros).tolist()):
        path = template.format(chunk_index=int(chunks[row]), file_index=int(file_numbers[row]))
        length = None if lengths is None else int(lengths[row])
        announced[int(episode)] = (root / path, length)
    return announced


class IncrementalReader:
    """Reads episodes of one LeRobot dataset as they appear; keys resolved on the first file.

    Parameters
    ----------
    root : Path
        Dataset root.
    action_key, state_key : str, optional
        Column names; resolved as the adapter does when None.
    """

    def __init__(
        self, root: Path, *, action_key: str | None = None, state_key: str | None = None
    ) -> None:
        self.root = root
        self.action_key, self.state_key = action_key, state_key
        self._keys: Keys | None = None

    def _resolve(self, file: Path) -> Keys:
        if self._keys is None:
            names = schema_names(file, self.root)
            self._keys = resolve_keys(
                names, file, self.root, action_key=self.action_key, state_key=self.state_key
            )
        return self._keys

    def _batch(self, parts: list[Part], info: dict[str, Any], layout: str) -> EpisodeBatch:
        columns = concat_parts(parts, self._keys)
        return assemble(self.root, info, layout, self._keys, columns, [])

    def read_episode_file(self, file: Path, *, info: dict[str, Any]) -> EpisodeBatch:
        """The one episode of a complete v2.1 episode file.

        Raises
        ------
        CalibraError, OSError, ValueError, KeyError
            The file cannot be read as an episode (half-written, wrong columns).
        """
        keys = self._resolve(file)
        part = read_part(file, keys=keys, root=self.root, layout="v2.1", warnings=[])
        return self._batch([part], info, "v2.1")

    def read_episodes(
        self,
        file: Path,
        wanted: dict[int, int | None],
        *,
        info: dict[str, Any],
        exclude: Collection[int] = (),
    ) -> EpisodeBatch | None:
        """The complete episodes among ``wanted`` in the v3.0 data file ``file``.

        Parameters
        ----------
        file : Path
            One ``data/chunk-*/file-*.parquet``.
        wanted : dict of int to int or None
            Episodes to read and their announced lengths; empty: every episode of the file.
        info : dict
            ``meta/info.json``.
        exclude : collection of int, default=()
            Episodes already read (left out).

        Returns
        -------
        EpisodeBatch or None
            The episodes whose rows are all present (every one found when the length is not
            announced); None when there is none yet.

        Raises
        ------
        CalibraError, OSError, ValueError, KeyError
            The file cannot be read (half-written, wrong columns).
        """
        import pyarrow.parquet as pq

        keys = self._resolve(file)
        columns = [keys.action, *([keys.state] if keys.state else []), *keys.optional]
        episodes = sorted(wanted) if wanted else None
        filters = [("episode_index", "in", episodes)] if episodes else None
        table = pq.read_table(file, columns=columns, filters=filters)
        where = relative_name(file, self.root)
        vectors = {k: column_vector(table.column(k), key=k, where=where) for k in keys.optional}
        index = vectors.get("episode_index")
        if index is None or table.num_rows == 0:
            return None
        counts = dict(zip(*np.unique(index, return_counts=True), strict=True))
        ready = [e for e, n in counts.items() if e not in exclude and _complete(e, n, wanted)]
        if not ready:
            return None
        action = column_matrix(table.column(keys.action), key=keys.action, where=where)
        state = None
        if keys.state:
            state = column_matrix(table.column(keys.state), key=keys.state, where=where)
        batch = self._batch([Part(table.num_rows, where, action, state, vectors)], info, "v3.0")
        return batch.select(np.flatnonzero(np.isin(batch.episode_index, ready)))


def _complete(episode: int, n_rows: int, wanted: dict[int, int | None]) -> bool:
    """All of an announced episode's rows are present (or no index to say how many)."""
    length = wanted.get(int(episode)) if wanted else None
    return length is None or n_rows >= length
