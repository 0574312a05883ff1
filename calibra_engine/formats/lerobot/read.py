"""LeRobot adapter: v2.1 (one parquet per episode) and v3.0 (many per file) to an EpisodeBatch.

Only the action, state, timestamp and index columns are read (never images or videos).
Files are trusted over ``meta/``: disagreements become ``batch.warnings``.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import DatasetError
from calibra_engine.formats.declared_schema import with_declared_schema_warnings
from calibra_engine.formats.lerobot.arrow_columns import concat_parts, schema_names
from calibra_engine.formats.lerobot.layout import (
    ACTION_KEYS,
    STATE_KEYS,
    assemble,
    data_files,
    read_info,
    read_part,
    resolve_keys,
)
from calibra_engine.formats.paths import require_exists

__all__ = ["ACTION_KEYS", "STATE_KEYS", "load_lerobot"]


def load_lerobot(
    path: str | os.PathLike[str],
    *,
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> EpisodeBatch:
    """Load a LeRobot v2.1 or v3.0 dataset into one EpisodeBatch.

    Parameters
    ----------
    path : path-like
        Dataset root, the directory holding ``meta/info.json`` and ``data/``.
    action_key : str, optional
        Action column; default the first of ``action``, ``actions`` present.
    state_key : str, optional
        State column; default the first of ``observation.state``, ``state``,
        ``observation.states`` present, else no state.
    progress : callable (n_files_done, n_files_total), optional
        Called after each data file is read.

    Returns
    -------
    EpisodeBatch
        ``action`` (n_steps, n_action_dims) float32, ``timestamp_s`` (n_steps,) float64 seconds
        (synthesized from ``frame_index / fps`` when the files have no ``timestamp``),
        ``fps_hz`` from ``info.json``; ``extras["gripper"]`` (n_steps, 1) when an action
        (else state) dimension is named like ``*gripper*``.

    Raises
    ------
    DatasetError
        Missing or invalid ``meta/info.json``, no episode files, an unreadable parquet file.
    SchemaError
        No action column, a non-numeric column, or action/state widths that differ.
    EpisodeError
        A v2.1 episode file with zero rows.
    """
    root = require_exists(path)
    info = read_info(root)
    files, layout, warnings = data_files(root, info)
    names = schema_names(files[0], root)
    keys = resolve_keys(names, files[0], root, action_key=action_key, state_key=state_key)
    parts = []
    for n_done, file in enumerate(files, start=1):
        parts.append(read_part(file, keys=keys, root=root, layout=layout, warnings=warnings))
        if progress is not None:
            progress(n_done, len(files))
    columns = concat_parts([p for p in parts if p.n_rows], keys)
    if columns.n_rows == 0:
        raise DatasetError(f"no steps: every data file under {root / 'data'} has 0 rows", path=root)
    batch = assemble(root, info, layout, keys, columns, warnings)
    return with_declared_schema_warnings(batch, info, keys, files[0])
