"""LeRobot dataset layout: ``meta/info.json``, data-file discovery, column keys; assembly into a batch.

Shared by :mod:`calibra_engine.formats.lerobot.read` (in memory),
:mod:`calibra_engine.formats.lerobot.chunks` (streaming) and
:mod:`calibra_engine.formats.lerobot.incremental` (live recording). Files are trusted over ``meta/``:
disagreements become warnings.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch
from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.lerobot.arrow_columns import (
    Columns,
    Keys,
    Part,
    column_matrix,
    column_vector,
    gripper_extras,
    row_order,
    step_timestamps,
)
from calibra_engine.formats.lerobot.meta_checks import check_episode_meta, check_totals
from calibra_engine.formats.paths import relative_name, walk_files

__all__ = [
    "ACTION_KEYS",
    "CHUNK_FILE",
    "EPISODE_FILE",
    "STATE_KEYS",
    "action_state",
    "assemble",
    "data_files",
    "declared_fps_hz",
    "feature_names",
    "read_info",
    "read_part",
    "resolve_keys",
]

ACTION_KEYS = ("action", "actions")
STATE_KEYS = ("observation.state", "state", "observation.states")
EPISODE_FILE = re.compile(r"episode_(\d+)\.parquet")
CHUNK_FILE = re.compile(r"file-(\d+)\.parquet")
_NUMBER = re.compile(r"(\d+)")


def read_info(root: Path) -> dict[str, Any]:
    """Parsed ``meta/info.json`` of a LeRobot dataset root.

    Raises
    ------
    DatasetError
        The file is missing, unreadable, not valid JSON, or not a JSON object.
    """
    info_path = root / "meta" / "info.json"
    if not root.is_dir():
        raise DatasetError(
            f"expected a LeRobot dataset directory (holding meta/info.json); {root} is a file",
            path=root,
        )
    if not info_path.is_file():
        found = sorted(p.name + ("/" if p.is_dir() else "") for p in root.iterdir())[:12]
        raise DatasetError(
            f"meta/info.json is missing in {root}: a LeRobot dataset needs it (codebase_version, "
            f"fps, features); found top-level entries {found}",
            path=info_path,
        )
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise DatasetError(
            f"meta/info.json in {root} is not valid JSON: {err.msg} at line {err.lineno} "
            f"column {err.colno}",
            path=info_path,
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"cannot read meta/info.json in {root}: {err}", path=info_path) from err
    if not isinstance(info, dict):
        raise DatasetError(
            f"meta/info.json in {root} must hold a JSON object; found {type(info).__name__}",
            path=info_path,
        )
    return info


def _numbers(path: Path) -> tuple[int, ...]:
    return tuple(int(n) for n in _NUMBER.findall(path.as_posix()))


def data_files(root: Path, info: dict[str, Any]) -> tuple[list[Path], str, list[str]]:
    """Sorted data files, their layout (``"v2.1"`` or ``"v3.0"``) and warnings about them."""
    data_dir = root / "data"
    if not data_dir.is_dir():
        raise DatasetError(f"expected a data/ directory in {root} next to meta/", path=root)
    parquet = [f for f in walk_files(data_dir, root=root, max_depth=4) if f.suffix == ".parquet"]
    per_episode = [f for f in parquet if EPISODE_FILE.fullmatch(f.name)]
    multi = [f for f in parquet if CHUNK_FILE.fullmatch(f.name)]
    declared = str(info.get("codebase_version", ""))
    warnings: list[str] = []
    if multi and (declared.startswith("v3") or not per_episode):
        files, layout = sorted(multi, key=lambda f: (_numbers(f.relative_to(data_dir)), f)), "v3.0"
    elif per_episode:
        files, layout = sorted(per_episode, key=lambda f: (_numbers(Path(f.name)), f)), "v2.1"
    else:
        raise DatasetError(
            f"no episode parquet files under data/ in {root}: expected "
            "data/chunk-*/episode_*.parquet (v2.1) or data/chunk-*/file-*.parquet (v3.0); "
            f"found {len(parquet)} other parquet files",
            path=data_dir,
        )
    if declared and declared[:2] != layout[:2]:
        warnings.append(
            f"info.json declares codebase_version {declared}; files are {layout} layout"
        )
    n_ignored = len(parquet) - len(files)
    if n_ignored:
        warnings.append(f"ignored {n_ignored} parquet files under data/ not in the {layout} layout")
    return files, layout, warnings


def resolve_keys(
    names: Sequence[str],
    file: Path,
    root: Path,
    *,
    action_key: str | None,
    state_key: str | None,
) -> Keys:
    """Action, state and optional columns to read, checked against ``names``."""
    where = relative_name(file, root)
    if action_key is None:
        action_key = next((k for k in ACTION_KEYS if k in names), None)
        if action_key is None:
            raise SchemaError(
                f"no action column: expected one of {list(ACTION_KEYS)} (or pass action_key); "
                f"found columns {list(names)} in {where}",
                path=file,
            )
    elif action_key not in names:
        raise SchemaError(
            f"action_key '{action_key}' not found; columns in {where}: {list(names)}", path=file
        )
    if state_key is None:
        state_key = next((k for k in STATE_KEYS if k in names), None)
    elif state_key not in names:
        raise SchemaError(
            f"state_key '{state_key}' not found; columns in {where}: {list(names)}", path=file
        )
    optional = ("timestamp", "frame_index", "episode_index", "task_index")
    return Keys(action_key, state_key, tuple(k for k in optional if k in names))


def read_part(file: Path, *, keys: Keys, root: Path, layout: str, warnings: list[str]) -> Part:
    """The ``keys`` columns of one data file (raises on a 0-row v2.1 episode file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    where = relative_name(file, root)
    wanted = [keys.action, *([keys.state] if keys.state else []), *keys.optional]
    try:
        with pq.ParquetFile(file) as parquet:
            names = parquet.schema_arrow.names
            missing = [c for c in wanted if c not in names]
            if missing:
                raise SchemaError(
                    f"expected columns {missing} (present in the first data file); missing in "
                    f"{where}, which has {names}",
                    path=file,
                )
            # small per-episode files read faster without pyarrow's thread pool
            table = parquet.read(columns=wanted, use_threads=layout != "v2.1")
    except (pa.ArrowException, OSError) as err:
        raise DatasetError(
            f"cannot read {where}: {err}; expected a complete parquet file", path=file
        ) from err
    name_index = EPISODE_FILE.fullmatch(file.name)
    if layout == "v2.1" and table.num_rows == 0:
        episode = int(name_index.group(1)) if name_index else -1
        raise EpisodeError(
            f"episode {episode} in {where} has 0 rows; every episode needs at least one step",
            episode_index=episode,
        )
    if layout == "v3.0" and table.num_rows == 0:
        warnings.append(f"{where} has 0 rows")
    vectors = {k: column_vector(table.column(k), key=k, where=where) for k in keys.optional}
    if "episode_index" not in vectors and layout == "v2.1" and name_index:
        vectors["episode_index"] = np.full(table.num_rows, int(name_index.group(1)), np.int64)
    elif "episode_index" not in vectors:
        raise SchemaError(
            f"expected an 'episode_index' column in {where} (many episodes per file); found "
            f"{table.column_names}",
            path=file,
        )
    action, state = action_state(table, keys, where=where, episodes=vectors["episode_index"])
    return Part(table.num_rows, where, action, state, vectors)


def action_state(
    table: Any, keys: Keys, *, where: str, episodes: NDArray[np.int64]
) -> tuple[NDArray, NDArray | None]:
    """The ``(n_rows, dim)`` action matrix of ``table`` and its state matrix (None without one).

    ``keys`` names the columns (:func:`resolve_keys`); ``episodes`` (shape (n_rows,)) lets a
    ragged row be reported with its episode.
    """
    action = column_matrix(
        table.column(keys.action), key=keys.action, where=where, episodes=episodes
    )
    state = None
    if keys.state:
        state = column_matrix(
            table.column(keys.state), key=keys.state, where=where, episodes=episodes
        )
    return action, state


def batch_from_rows(
    action: NDArray,
    state: NDArray | None,
    vectors: dict[str, NDArray],
    *,
    info: dict[str, Any],
    keys: Keys,
    source: DatasetSource,
    warnings: list[str],
    metadata_warnings: bool = True,
    check_episodes: Callable[[NDArray[np.int64], NDArray[np.int64]], None] | None = None,
) -> EpisodeBatch:
    """One EpisodeBatch from concatenated rows: sorted, split into episodes, timed, named.

    ``check_episodes(episode_index, lengths)`` runs once the episodes are known (it may add to
    ``warnings`` or raise). ``metadata_warnings=False`` keeps info.json complaints (fps,
    names) out of ``warnings``, for readers that call this once per chunk.
    """
    order = row_order(vectors["episode_index"], vectors.get("frame_index"))
    if order is not None:
        warnings.append("rows were not in (episode_index, frame_index) order; sorted them")
        vectors = {k: v[order] for k, v in vectors.items()}
        action = action[order]
        state = None if state is None else state[order]
    episodes = vectors["episode_index"].astype(np.int64, copy=False)
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    offsets = np.r_[starts, episodes.size].astype(np.int64)
    info_warnings = warnings if metadata_warnings else []
    fps_hz = declared_fps_hz(info, info_warnings)
    timestamp_s, synthesized = step_timestamps(vectors, offsets, fps_hz)
    features = info.get("features") if isinstance(info.get("features"), dict) else {}
    action_names = feature_names(features, keys.action, action.shape[1], info_warnings)
    state_names = (
        () if state is None else feature_names(features, keys.state, state.shape[1], info_warnings)
    )
    if check_episodes is not None:
        check_episodes(episodes[starts], np.diff(offsets))
    return EpisodeBatch(
        action=action,
        state=state,
        timestamp_s=timestamp_s,
        offsets=offsets,
        episode_index=episodes[starts],
        task_index=vectors["task_index"][starts] if "task_index" in vectors else None,
        fps_hz=fps_hz,
        timestamps_synthesized=synthesized,
        action_names=action_names,
        state_names=state_names,
        extras=gripper_extras(action, action_names, state, state_names),
        source=source,
        warnings=tuple(warnings),
    )


def assemble(
    root: Path,
    info: dict[str, Any],
    layout: str,
    keys: Keys,
    columns: Columns,
    warnings: list[str],
) -> EpisodeBatch:
    """One EpisodeBatch from concatenated ``columns``, cross-checked against the metadata."""

    def cross_check(episode_index: NDArray[np.int64], lengths: NDArray[np.int64]) -> None:
        warnings.extend(check_totals(info, episode_index.size, columns.n_rows))
        warnings.extend(check_episode_meta(root, layout, episode_index, lengths))

    return batch_from_rows(
        columns.action,
        columns.state,
        dict(columns.vectors),
        info=info,
        keys=keys,
        source=DatasetSource("lerobot", str(root), str(info.get("codebase_version") or layout)),
        warnings=warnings,
        check_episodes=cross_check,
    )


def declared_fps_hz(info: dict[str, Any], warnings: list[str]) -> float | None:
    """``info["fps"]`` in hertz, or None (with a warning) when missing or not positive."""
    fps = info.get("fps")
    if isinstance(fps, (int, float)) and not isinstance(fps, bool) and fps > 0:
        return float(fps)
    warnings.append(f"info.json declares no valid fps (found {fps!r}); fps_hz is unknown")
    return None


# -- metadata cross-checks: meta/ is a hint, the files are the truth -------------------------


def feature_names(
    features: dict[str, Any], key: str, width: int, warnings: list[str]
) -> tuple[str, ...]:
    """Names from ``features[key]["names"]``: flat list, nested ``[[...]]`` or ``{"motors": [...]}``."""
    raw = features.get(key, {}).get("names") if isinstance(features.get(key), dict) else None
    if isinstance(raw, dict):
        raw = [
            name for group in raw.values() for name in (group if isinstance(group, list) else [])
        ]
    elif isinstance(raw, list) and raw and all(isinstance(group, list) for group in raw):
        raw = [name for group in raw for name in group]
    if not isinstance(raw, list) or not raw:
        return ()
    if len(raw) != width:
        warnings.append(
            f"info.json features['{key}'] lists {len(raw)} names; the data has {width} values "
            "per step; using generated names"
        )
        return ()
    return tuple(str(name) for name in raw)
