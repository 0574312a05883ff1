"""LeRobot adapter: v2.1 (one parquet per episode) and v3.0 (many per file) to an EpisodeBatch.

Only the action, state, timestamp and index columns are read (never images or videos).
Files are trusted over ``meta/``: disagreements become ``batch.warnings``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch
from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats._paths import relative_name, require_exists, walk_files

__all__ = ["ACTION_KEYS", "STATE_KEYS", "is_lerobot", "load_lerobot"]

ACTION_KEYS = ("action", "actions")
STATE_KEYS = ("observation.state", "state", "observation.states")
_EPISODE_FILE = re.compile(r"episode_(\d+)\.parquet")
_CHUNK_FILE = re.compile(r"file-(\d+)\.parquet")
_NUMBER = re.compile(r"(\d+)")


def is_lerobot(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a directory holding ``meta/info.json`` (no file is opened)."""
    return (Path(path) / "meta" / "info.json").is_file()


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
    info = _read_info(root)
    files, layout, warnings = _data_files(root, info)
    schema_names = _schema_names(files[0], root)
    keys = _resolve_keys(schema_names, files[0], root, action_key=action_key, state_key=state_key)
    parts = []
    for n_done, file in enumerate(files, start=1):
        parts.append(_read_part(file, keys=keys, root=root, layout=layout, warnings=warnings))
        if progress is not None:
            progress(n_done, len(files))
    columns = _concat([p for p in parts if p.n_rows], keys)
    if columns.n_rows == 0:
        raise DatasetError(f"no steps: every data file under {root / 'data'} has 0 rows", path=root)
    return _assemble(root, info, layout, keys, columns, warnings)


def _read_info(root: Path) -> dict[str, Any]:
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


@dataclass(frozen=True)
class _Keys:
    action: str
    state: str | None
    optional: tuple[str, ...]  # of timestamp, frame_index, episode_index, task_index


@dataclass(frozen=True)
class _Part:
    n_rows: int
    where: str
    action: NDArray
    state: NDArray | None
    vectors: dict[str, NDArray]


def _numbers(path: Path) -> tuple[int, ...]:
    return tuple(int(n) for n in _NUMBER.findall(path.as_posix()))


def _data_files(root: Path, info: dict[str, Any]) -> tuple[list[Path], str, list[str]]:
    data_dir = root / "data"
    if not data_dir.is_dir():
        raise DatasetError(f"expected a data/ directory in {root} next to meta/", path=root)
    parquet = [f for f in walk_files(data_dir, root=root, max_depth=4) if f.suffix == ".parquet"]
    per_episode = [f for f in parquet if _EPISODE_FILE.fullmatch(f.name)]
    multi = [f for f in parquet if _CHUNK_FILE.fullmatch(f.name)]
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


def _schema_names(file: Path, root: Path) -> list[str]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return list(pq.read_schema(file).names)
    except (pa.ArrowException, OSError) as err:
        raise DatasetError(
            f"cannot read {relative_name(file, root)} as parquet: {err}", path=file
        ) from err


def _resolve_keys(
    names: Sequence[str],
    file: Path,
    root: Path,
    *,
    action_key: str | None,
    state_key: str | None,
) -> _Keys:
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
    return _Keys(action_key, state_key, tuple(k for k in optional if k in names))


def _read_part(file: Path, *, keys: _Keys, root: Path, layout: str, warnings: list[str]) -> _Part:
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
    name_index = _EPISODE_FILE.fullmatch(file.name)
    if layout == "v2.1" and table.num_rows == 0:
        episode = int(name_index.group(1)) if name_index else -1
        raise EpisodeError(
            f"episode {episode} in {where} has 0 rows; every episode needs at least one step",
            episode_index=episode,
        )
    if layout == "v3.0" and table.num_rows == 0:
        warnings.append(f"{where} has 0 rows")
    vectors = {k: _vector(table.column(k), key=k, where=where) for k in keys.optional}
    if "episode_index" not in vectors and layout == "v2.1" and name_index:
        vectors["episode_index"] = np.full(table.num_rows, int(name_index.group(1)), np.int64)
    elif "episode_index" not in vectors:
        raise SchemaError(
            f"expected an 'episode_index' column in {where} (many episodes per file); found "
            f"{table.column_names}",
            path=file,
        )
    episodes = vectors["episode_index"]
    action = _matrix(table.column(keys.action), key=keys.action, where=where, episodes=episodes)
    state = None
    if keys.state:
        state = _matrix(table.column(keys.state), key=keys.state, where=where, episodes=episodes)
    return _Part(table.num_rows, where, action, state, vectors)


def _matrix(column: Any, *, key: str, where: str, episodes: NDArray | None = None) -> NDArray:
    """(n_rows, width) ndarray from a list, fixed-size-list or scalar Arrow column."""
    import pyarrow as pa

    array = column.combine_chunks()
    n_rows = len(array)
    kind = array.type
    if array.null_count:
        row = int(np.flatnonzero(array.is_null().to_numpy(zero_copy_only=False))[0])
        raise SchemaError(f"column '{key}' is null at row {row} of {where}; expected a value")
    if pa.types.is_fixed_size_list(kind):
        width, values = kind.list_size, array.flatten()
    elif pa.types.is_list(kind) or pa.types.is_large_list(kind):
        lengths = array.value_lengths().to_numpy(zero_copy_only=False)
        width = int(lengths[0]) if n_rows else 0
        bad = np.flatnonzero(lengths != width)
        if bad.size:
            row = int(bad[0])
            episode = "" if episodes is None else f" (episode {int(episodes[row])})"
            raise SchemaError(
                f"column '{key}' must have the same width on every row; row 0 of {where} has "
                f"{width} values, row {row}{episode} has {int(lengths[row])}"
            )
        values = array.flatten()
    else:
        width, values = 1, array
    value_type = values.type
    if not (
        pa.types.is_floating(value_type)
        or pa.types.is_integer(value_type)
        or pa.types.is_boolean(value_type)
    ):
        raise SchemaError(
            f"column '{key}' in {where} has type {kind}; expected numbers or lists of numbers"
        )
    return values.to_numpy(zero_copy_only=False).reshape(n_rows, width)


def _vector(column: Any, *, key: str, where: str) -> NDArray:
    matrix = _matrix(column, key=key, where=where)
    if matrix.shape[1] != 1:
        raise SchemaError(
            f"column '{key}' in {where} must hold one value per step; found {matrix.shape[1]}"
        )
    return matrix[:, 0]


@dataclass(frozen=True)
class _Columns:
    n_rows: int
    action: NDArray
    state: NDArray | None
    vectors: dict[str, NDArray]


def _check_width(parts: list[_Part], key: str, attribute: str) -> None:
    first = parts[0]
    width = getattr(first, attribute).shape[1]
    for part in parts[1:]:
        found = getattr(part, attribute).shape[1]
        if found != width:
            episode = int(part.vectors["episode_index"][0])
            raise SchemaError(
                f"expected column '{key}' with {width} values per step (as in {first.where}); "
                f"found {found} in {part.where} (episode {episode})"
            )


def _concat(parts: list[_Part], keys: _Keys) -> _Columns:
    if not parts:
        return _Columns(0, np.zeros((0, 0), np.float32), None, {})
    _check_width(parts, keys.action, "action")
    state = None
    if keys.state:
        _check_width(parts, keys.state, "state")
        state = np.concatenate([p.state for p in parts])
    vectors = {k: np.concatenate([p.vectors[k] for p in parts]) for k in parts[0].vectors}
    return _Columns(
        sum(p.n_rows for p in parts), np.concatenate([p.action for p in parts]), state, vectors
    )


def _row_order(episodes: NDArray, frames: NDArray | None) -> NDArray | None:
    """Stable (episode_index, frame_index) order, or None when rows are already in it."""
    step = np.diff(episodes)
    in_order = bool((step >= 0).all())
    if in_order and frames is not None:
        in_order = bool((np.diff(frames)[step == 0] >= 0).all())
    if in_order:
        return None
    if frames is None:
        return np.argsort(episodes, kind="stable")
    return np.lexsort((frames, episodes))


def _assemble(
    root: Path,
    info: dict[str, Any],
    layout: str,
    keys: _Keys,
    columns: _Columns,
    warnings: list[str],
) -> EpisodeBatch:
    vectors = dict(columns.vectors)
    action, state = columns.action, columns.state
    order = _row_order(vectors["episode_index"], vectors.get("frame_index"))
    if order is not None:
        warnings.append("rows were not in (episode_index, frame_index) order; sorted them")
        vectors = {k: v[order] for k, v in vectors.items()}
        action = action[order]
        state = None if state is None else state[order]
    episodes = vectors["episode_index"].astype(np.int64, copy=False)
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    offsets = np.r_[starts, columns.n_rows].astype(np.int64)
    fps_hz = _fps_hz(info, warnings)
    timestamp_s, synthesized = _timestamps(vectors, offsets, fps_hz)
    features = info.get("features") if isinstance(info.get("features"), dict) else {}
    action_names = _feature_names(features, keys.action, action.shape[1], warnings)
    state_names = (
        () if state is None else _feature_names(features, keys.state, state.shape[1], warnings)
    )
    batch_episodes = episodes[starts]
    lengths = np.diff(offsets)
    warnings.extend(_check_totals(info, batch_episodes.size, columns.n_rows))
    warnings.extend(_check_episode_meta(root, layout, batch_episodes, lengths))
    return EpisodeBatch(
        action=action,
        state=state,
        timestamp_s=timestamp_s,
        offsets=offsets,
        episode_index=batch_episodes,
        task_index=vectors["task_index"][starts] if "task_index" in vectors else None,
        fps_hz=fps_hz,
        timestamps_synthesized=synthesized,
        action_names=action_names,
        state_names=state_names,
        extras=_gripper(action, action_names, state, state_names),
        source=DatasetSource("lerobot", str(root), str(info.get("codebase_version") or layout)),
        warnings=tuple(warnings),
    )


def _fps_hz(info: dict[str, Any], warnings: list[str]) -> float | None:
    fps = info.get("fps")
    if isinstance(fps, (int, float)) and not isinstance(fps, bool) and fps > 0:
        return float(fps)
    warnings.append(f"info.json declares no valid fps (found {fps!r}); fps_hz is unknown")
    return None


def _timestamps(
    vectors: dict[str, NDArray], offsets: NDArray[np.int64], fps_hz: float | None
) -> tuple[NDArray[np.float64], bool]:
    if "timestamp" in vectors:
        return vectors["timestamp"].astype(np.float64), False
    if fps_hz is None:
        raise SchemaError(
            "cannot build timestamps: the data files have no 'timestamp' column and "
            "meta/info.json declares no fps"
        )
    lengths = np.diff(offsets)
    frames = vectors.get("frame_index")
    if frames is None:
        frames = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lengths)
    return frames.astype(np.float64) / fps_hz, True


def _gripper(
    action: NDArray,
    action_names: tuple[str, ...],
    state: NDArray | None,
    state_names: tuple[str, ...],
) -> dict[str, NDArray]:
    for values, names in ((action, action_names), (state, state_names)):
        hits = [i for i, name in enumerate(names) if "gripper" in name.lower()]
        if values is not None and hits:
            return {"gripper": values[:, hits[0] : hits[0] + 1]}
    return {}


# -- metadata cross-checks: meta/ is a hint, the files are the truth -------------------------


def _feature_names(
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


def _check_totals(info: dict[str, Any], n_episodes: int, n_steps: int) -> list[str]:
    messages = []
    for key, found, word in (
        ("total_episodes", n_episodes, "episodes"),
        ("total_frames", n_steps, "frames"),
    ):
        declared = info.get(key)
        if isinstance(declared, int) and declared != found:
            messages.append(f"info.json declares {declared} {word}, {found} found")
    return messages


def _check_episode_meta(
    root: Path, layout: str, episodes: NDArray[np.int64], lengths: NDArray[np.int64]
) -> list[str]:
    """Compare ``meta/episodes.jsonl`` (v2.1) or ``meta/episodes/*.parquet`` (v3.0) with the data."""
    if layout == "v2.1":
        source, table = "meta/episodes.jsonl", _episodes_jsonl(root / "meta" / "episodes.jsonl")
    else:
        source, table = (
            "meta/episodes/*.parquet",
            _episodes_parquet(root / "meta" / "episodes", root),
        )
    if isinstance(table, str):
        return [table]
    if table is None:
        return []
    meta_episodes, meta_lengths = table
    messages = []
    missing = np.setdiff1d(meta_episodes, episodes)
    if missing.size or meta_episodes.size != episodes.size:
        messages.append(
            f"{source} lists {meta_episodes.size} episodes, {episodes.size} found in data/"
            + (f" (missing: {_first(missing)})" if missing.size else "")
        )
    extra = np.setdiff1d(episodes, meta_episodes)
    if extra.size:
        messages.append(f"data/ holds episodes not listed in {source}: {_first(extra)}")
    _, meta_at, data_at = np.intersect1d(meta_episodes, episodes, return_indices=True)
    differ = np.flatnonzero(meta_lengths[meta_at] != lengths[data_at])
    if differ.size:
        shown = ", ".join(
            f"episode {int(episodes[data_at[i]])}: {int(meta_lengths[meta_at[i]])} declared, "
            f"{int(lengths[data_at[i]])} found"
            for i in differ[:5]
        )
        more = f" and {differ.size - 5} more" if differ.size > 5 else ""
        messages.append(
            f"{source} lengths differ from the data for {differ.size} episodes ({shown}{more})"
        )
    return messages


def _first(values: NDArray, n_shown: int = 10) -> str:
    shown = ", ".join(str(int(v)) for v in values[:n_shown])
    return shown + (f" and {values.size - n_shown} more" if values.size > n_shown else "")


def _episodes_jsonl(path: Path) -> tuple[NDArray, NDArray] | str | None:
    if not path.is_file():
        return None
    episodes, lengths = [], []
    with path.open(encoding="utf-8") as lines:
        for line_number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                episodes.append(int(record["episode_index"]))
                lengths.append(int(record["length"]))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                return (
                    f"meta/episodes.jsonl line {line_number} is not an episode record "
                    f"({type(err).__name__}: {err}); episode lengths not cross-checked"
                )
    return np.asarray(episodes, np.int64), np.asarray(lengths, np.int64)


def _episodes_parquet(directory: Path, root: Path) -> tuple[NDArray, NDArray] | str | None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not directory.is_dir():
        return None
    episodes, lengths = [], []
    for file in (
        f for f in walk_files(directory, root=root, max_depth=4) if f.suffix == ".parquet"
    ):
        try:
            table = pq.read_table(file, columns=["episode_index", "length"])
        except (pa.ArrowException, OSError, KeyError) as err:
            return f"cannot read {relative_name(file, root)} ({err}); episode lengths not cross-checked"
        episodes.append(
            _vector(table.column("episode_index"), key="episode_index", where=str(file))
        )
        lengths.append(_vector(table.column("length"), key="length", where=str(file)))
    if not episodes:
        return None
    return np.concatenate(episodes).astype(np.int64), np.concatenate(lengths).astype(np.int64)
