"""Write small synthetic LeRobot v2.1 / v3.0 datasets with pyarrow, in the real on-disk layouts.

Usage::

    root = write_lerobot_v3(tmp_path / "ds", actions=[np.zeros((5, 7)), np.ones((3, 7))])
    root = write_lerobot_v21(tmp_path / "ds", actions, states, fps=20, value_type="list")

Both return the dataset root. Defaults mirror real LeRobot files: ``fixed_size_list<float>``
action/state columns, float32 ``timestamp`` = frame_index / fps, int64 index columns.

The columns and the v3.0 files come from the product's writer
(:mod:`calibra_engine.formats.lerobot.write`); this module only adds what tests need beyond
it: other value types, missing columns, image columns, shuffled rows, the v2.1 layout.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from calibra_engine.formats.lerobot.write import (
    features_document,
    frames_table,
    write_lerobot_v3_files,
)

__all__ = ["episode_table", "write_lerobot_v3", "write_lerobot_v21"]

SYNTHETIC_TASK = "synthetic task"


def _values_column(values: np.ndarray, value_type: str) -> pa.Array:
    """(n, d) array -> Arrow column: fixed_size_list<float>, list<double> or scalar."""
    values = np.asarray(values)
    if value_type == "scalar":
        return pa.array(values.reshape(len(values), -1)[:, 0].astype(np.float32))
    if value_type == "list":
        flat = pa.array(values.astype(np.float64).ravel())
        offsets = pa.array(np.arange(len(values) + 1, dtype=np.int32) * values.shape[1])
        return pa.ListArray.from_arrays(offsets, flat)
    if value_type == "fixed_size_list":
        return pa.FixedSizeListArray.from_arrays(
            pa.array(values.astype(np.float32).ravel()), values.shape[1]
        )
    raise ValueError(f"value_type must be fixed_size_list, list or scalar; got {value_type!r}")


def episode_table(
    action: np.ndarray,
    state: np.ndarray | None,
    *,
    episode_index: int,
    task_index: int = 0,
    start_index: int = 0,
    timestamp: np.ndarray | None = None,
    fps: float = 30,
    action_key: str = "action",
    state_key: str = "observation.state",
    value_type: str = "fixed_size_list",
    timestamp_dtype: type = np.float32,
    with_timestamp: bool = True,
    with_frame_index: bool = True,
    image_key: str | None = None,
) -> pa.Table:
    """One episode as an Arrow table with LeRobot's columns (action first, like real files)."""
    n_steps = len(action)
    frame_index = np.arange(n_steps, dtype=np.int64)
    stamps = frame_index / fps if timestamp is None else np.asarray(timestamp)
    values = np.asarray(action)
    table = frames_table(
        values if values.ndim == 2 else values.reshape(n_steps, 1),
        None if state is None else np.asarray(state),
        episode_index=np.full(n_steps, episode_index, dtype=np.int64),
        frame_index=frame_index,
        timestamp_s=stamps,
        task_index=np.full(n_steps, task_index, dtype=np.int64),
        first_index=start_index,
        action_key=action_key,
        state_key=state_key,
    )
    keys = [action_key] + ([] if state is None else [state_key])
    if value_type != "fixed_size_list":
        for key in keys:
            source = action if key == action_key else state
            position = table.column_names.index(key)
            table = table.set_column(position, key, _values_column(source, value_type))
    if timestamp_dtype is not np.float32:
        position = table.column_names.index("timestamp")
        table = table.set_column(position, "timestamp", pa.array(stamps.astype(timestamp_dtype)))
    drop = [
        name
        for name, kept in (("timestamp", with_timestamp), ("frame_index", with_frame_index))
        if not kept
    ]
    table = table.drop_columns(drop)
    if image_key is not None:
        images = pa.array(
            [{"bytes": b"\x89PNG not an image", "path": f"frame_{i:06d}.png"} for i in frame_index]
        )
        table = table.add_column(len(keys), image_key, images)
    return table


def _features(
    actions: Sequence[np.ndarray],
    states: Sequence[np.ndarray] | None,
    *,
    action_key: str,
    state_key: str,
    action_names: Any,
    state_names: Any,
) -> dict[str, Any]:
    width = np.asarray(actions[0]).reshape(len(actions[0]), -1).shape[1]
    state_width = None if states is None else np.asarray(states[0]).shape[1]
    features = features_document(
        [f"a{i}" for i in range(width)],
        None if state_width is None else [f"s{i}" for i in range(state_width)],
        action_key=action_key,
        state_key=state_key,
    )
    # names as given (LeRobot also allows a mapping), not only lists
    if action_names is not None:
        features[action_key]["names"] = action_names
    if states is not None and state_names is not None:
        features[state_key]["names"] = state_names
    return features


def _write_info(meta: Path, info: dict[str, Any], overrides: Mapping[str, Any] | None) -> None:
    meta.mkdir(parents=True, exist_ok=True)
    info.update(overrides or {})
    (meta / "info.json").write_text(json.dumps(info, indent=4))


def _tables(
    actions: Sequence[np.ndarray],
    states: Sequence[np.ndarray] | None,
    *,
    timestamps: Sequence[np.ndarray] | None,
    episode_indices: Sequence[int] | None,
    task_indices: Sequence[int] | None,
    table_options: dict[str, Any],
) -> tuple[list[int], list[pa.Table]]:
    episodes = list(range(len(actions))) if episode_indices is None else list(episode_indices)
    tasks = [0] * len(actions) if task_indices is None else list(task_indices)
    tables, start = [], 0
    for i, action in enumerate(actions):
        tables.append(
            episode_table(
                np.asarray(action),
                None if states is None else np.asarray(states[i]),
                episode_index=episodes[i],
                task_index=tasks[i],
                start_index=start,
                timestamp=None if timestamps is None else timestamps[i],
                **table_options,
            )
        )
        start += len(action)
    return episodes, tables


def write_lerobot_v3(
    root: str | Path,
    actions: Sequence[np.ndarray],
    states: Sequence[np.ndarray] | None = None,
    *,
    fps: float = 30,
    timestamps: Sequence[np.ndarray] | None = None,
    action_key: str = "action",
    state_key: str = "observation.state",
    episode_indices: Sequence[int] | None = None,
    task_indices: Sequence[int] | None = None,
    action_names: Any = None,
    state_names: Any = None,
    episodes_per_file: int | None = None,
    value_type: str = "fixed_size_list",
    timestamp_dtype: type = np.float32,
    with_timestamp: bool = True,
    with_frame_index: bool = True,
    image_key: str | None = None,
    shuffle_seed: int | None = None,
    write_episodes_meta: bool = True,
    info_overrides: Mapping[str, Any] | None = None,
) -> Path:
    """Write a LeRobot v3.0 dataset: ``data/chunk-000/file-XXX.parquet`` (many episodes each).

    ``episodes_per_file`` (default: all in one file) splits episodes over files;
    ``shuffle_seed`` permutes the rows inside each data file (episode_index and frame_index
    kept), ``meta/episodes/chunk-000/file-000.parquet`` holds the episode index unless
    ``write_episodes_meta=False``; ``info_overrides`` replaces keys of ``meta/info.json``.
    """
    root = Path(root)
    options = dict(
        fps=fps,
        action_key=action_key,
        state_key=state_key,
        value_type=value_type,
        timestamp_dtype=timestamp_dtype,
        with_timestamp=with_timestamp,
        with_frame_index=with_frame_index,
        image_key=image_key,
    )
    episodes, tables = _tables(
        actions,
        states,
        timestamps=timestamps,
        episode_indices=episode_indices,
        task_indices=task_indices,
        table_options=options,
    )
    per_file = episodes_per_file or len(tables)
    files, file_of_episode = [], []
    for file_index, first in enumerate(range(0, len(tables), per_file)):
        table = pa.concat_tables(tables[first : first + per_file])
        if shuffle_seed is not None:
            order = np.random.default_rng(shuffle_seed + file_index).permutation(table.num_rows)
            table = table.take(pa.array(order))
        files.append(table)
        file_of_episode += [file_index] * len(tables[first : first + per_file])
    task_index = np.zeros(len(tables), np.int64) if task_indices is None else task_indices
    features = _features(
        actions,
        states,
        action_key=action_key,
        state_key=state_key,
        action_names=action_names,
        state_names=state_names,
    )
    return write_lerobot_v3_files(
        root,
        files,
        episode_index=np.asarray(episodes, dtype=np.int64),
        lengths=np.array([t.num_rows for t in tables], dtype=np.int64),
        task_index=np.asarray(task_index, dtype=np.int64),
        tasks=[SYNTHETIC_TASK] * (int(np.max(task_index, initial=0)) + 1),
        fps_hz=fps,
        features=features,
        file_index=np.asarray(file_of_episode, dtype=np.int64),
        robot_type="synthetic",
        write_episodes_index=write_episodes_meta,
        info_overrides=info_overrides,
        overwrite=True,
    )


def write_lerobot_v21(
    root: str | Path,
    actions: Sequence[np.ndarray],
    states: Sequence[np.ndarray] | None = None,
    *,
    fps: float = 30,
    timestamps: Sequence[np.ndarray] | None = None,
    action_key: str = "action",
    state_key: str = "observation.state",
    episode_indices: Sequence[int] | None = None,
    task_indices: Sequence[int] | None = None,
    action_names: Any = None,
    state_names: Any = None,
    chunks_size: int = 1000,
    value_type: str = "fixed_size_list",
    timestamp_dtype: type = np.float32,
    with_timestamp: bool = True,
    with_frame_index: bool = True,
    image_key: str | None = None,
    write_episodes_jsonl: bool = True,
    info_overrides: Mapping[str, Any] | None = None,
) -> Path:
    """Write a LeRobot v2.1 dataset: ``data/chunk-XXX/episode_XXXXXX.parquet``, one per episode.

    Episode ``e`` goes to chunk ``e // chunks_size``; ``meta/episodes.jsonl`` lists
    ``{"episode_index", "tasks", "length"}`` per episode unless ``write_episodes_jsonl=False``.
    """
    root = Path(root)
    options = dict(
        fps=fps,
        action_key=action_key,
        state_key=state_key,
        value_type=value_type,
        timestamp_dtype=timestamp_dtype,
        with_timestamp=with_timestamp,
        with_frame_index=with_frame_index,
        image_key=image_key,
    )
    episodes, tables = _tables(
        actions,
        states,
        timestamps=timestamps,
        episode_indices=episode_indices,
        task_indices=task_indices,
        table_options=options,
    )
    for episode, table in zip(episodes, tables, strict=True):
        chunk = root / "data" / f"chunk-{episode // chunks_size:03d}"
        chunk.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, chunk / f"episode_{episode:06d}.parquet")
    (root / "meta").mkdir(parents=True, exist_ok=True)
    if write_episodes_jsonl:
        lines = [
            json.dumps({"episode_index": e, "tasks": ["synthetic task"], "length": t.num_rows})
            for e, t in zip(episodes, tables, strict=True)
        ]
        (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    (root / "meta" / "tasks.jsonl").write_text('{"task_index": 0, "task": "synthetic task"}\n')
    info = {
        "codebase_version": "v2.1",
        "robot_type": "synthetic",
        "total_episodes": len(tables),
        "total_frames": sum(t.num_rows for t in tables),
        "total_tasks": 1,
        "total_chunks": max(episodes, default=0) // chunks_size + 1,
        "chunks_size": chunks_size,
        "fps": fps,
        "splits": {"train": f"0:{len(tables)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "features": _features(
            actions,
            states,
            action_key=action_key,
            state_key=state_key,
            action_names=action_names,
            state_names=state_names,
        ),
    }
    _write_info(root / "meta", info, info_overrides)
    return root
