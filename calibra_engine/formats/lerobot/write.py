"""Write LeRobot v3.0 datasets: data files, episode index, tasks, info and stats.

The one v3.0 writer of the project. :func:`write_lerobot_v3` writes an
:class:`~calibra_engine.batch.EpisodeBatch`; it is built from public pieces
(:func:`frames_table`, :func:`features_document`, :func:`episode_index_columns`,
:func:`feature_stats`, :func:`write_lerobot_v3_files`) that the filtered-copy export
(:mod:`calibra_engine.formats.lerobot.export`) and the test fixtures reuse, so the on-disk
layout calibra writes is defined once, here.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import DatasetError

__all__ = [
    "V3_DATA_PATH",
    "V3_EPISODES_FILE",
    "episode_index_columns",
    "feature_stats",
    "features_document",
    "frames_table",
    "write_json",
    "write_lerobot_v3",
    "write_lerobot_v3_files",
]

V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
_INDEX_FEATURES = (
    ("timestamp", "float32"),
    ("frame_index", "int64"),
    ("episode_index", "int64"),
    ("index", "int64"),
    ("task_index", "int64"),
)


def write_json(path: Path, document: Any, *, indent: int = 4) -> None:
    """Write ``document`` as indented JSON at ``path`` (parents created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=indent) + "\n", encoding="utf-8")


def _fixed_list(values: NDArray) -> Any:
    import pyarrow as pa

    values = np.ascontiguousarray(values, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def frames_table(
    action: NDArray,
    state: NDArray | None,
    *,
    episode_index: NDArray[np.int64],
    frame_index: NDArray[np.int64],
    timestamp_s: NDArray[np.float64],
    task_index: NDArray[np.int64],
    first_index: int = 0,
    action_key: str = "action",
    state_key: str = "observation.state",
) -> Any:
    """Per-step LeRobot columns as an Arrow table, action first as in real files.

    Parameters
    ----------
    action : ndarray of shape (n_steps, d_action)
        Stored as ``fixed_size_list<float32>``.
    state : ndarray of shape (n_steps, d_state) or None
    episode_index, frame_index, task_index : ndarray of shape (n_steps,)
        Per-step integers (int64).
    timestamp_s : ndarray of shape (n_steps,)
        Seconds from the episode start; stored as float32, as LeRobot does.
    first_index : int, default=0
        Global ``index`` of the first row.
    action_key, state_key : str
        Column names.

    Returns
    -------
    pyarrow.Table
        ``n_steps`` rows.
    """
    import pyarrow as pa

    n_steps = len(action)
    columns = {action_key: _fixed_list(action)}
    if state is not None:
        columns[state_key] = _fixed_list(state)
    columns["timestamp"] = pa.array(np.asarray(timestamp_s).astype(np.float32))
    columns["frame_index"] = pa.array(np.asarray(frame_index, dtype=np.int64))
    columns["episode_index"] = pa.array(np.asarray(episode_index, dtype=np.int64))
    columns["index"] = pa.array(np.arange(first_index, first_index + n_steps, dtype=np.int64))
    columns["task_index"] = pa.array(np.asarray(task_index, dtype=np.int64))
    return pa.table(columns)


def features_document(
    action_names: Sequence[str],
    state_names: Sequence[str] | None,
    *,
    action_key: str = "action",
    state_key: str = "observation.state",
) -> dict[str, Any]:
    """``info.json`` ``features`` for float32 action/state vectors and the index columns."""
    features: dict[str, Any] = {
        action_key: {"dtype": "float32", "shape": [len(action_names)], "names": list(action_names)}
    }
    if state_names is not None:
        features[state_key] = {
            "dtype": "float32",
            "shape": [len(state_names)],
            "names": list(state_names),
        }
    for key, dtype in _INDEX_FEATURES:
        features[key] = {"dtype": dtype, "shape": [1], "names": None}
    return features


def episode_index_columns(
    lengths: NDArray[np.int64], *, file_index: NDArray[np.int64] | None = None
) -> dict[str, NDArray[np.int64]]:
    """The location columns of v3.0 ``meta/episodes`` for episodes stored in row order.

    Parameters
    ----------
    lengths : ndarray of shape (n_episodes,)
        Steps per episode, in the order their rows are stored.
    file_index : ndarray of shape (n_episodes,), optional
        Data file (in ``chunk-000``) of each episode; all 0 when absent.

    Returns
    -------
    dict of str to ndarray of shape (n_episodes,)
        ``data/chunk_index``, ``data/file_index``, ``dataset_from_index``,
        ``dataset_to_index`` (global row range) and ``meta/episodes/{chunk,file}_index``.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    zeros = np.zeros(lengths.size, dtype=np.int64)
    ends = np.cumsum(lengths)
    return {
        "data/chunk_index": zeros,
        "data/file_index": zeros if file_index is None else np.asarray(file_index, np.int64),
        "dataset_from_index": ends - lengths,
        "dataset_to_index": ends,
        "meta/episodes/chunk_index": zeros,
        "meta/episodes/file_index": zeros,
    }


def feature_stats(values: NDArray) -> dict[str, list]:
    """LeRobot ``stats.json`` entry (min, max, mean, std, count) of (n_steps, d) values."""
    values = np.asarray(values, dtype=np.float64)
    with np.errstate(all="ignore"):
        return {
            "min": np.nanmin(values, axis=0).tolist(),
            "max": np.nanmax(values, axis=0).tolist(),
            "mean": np.nanmean(values, axis=0).tolist(),
            "std": np.nanstd(values, axis=0).tolist(),
            "count": [int(values.shape[0])],
        }


def _info(
    n_episodes: int, n_steps: int, *, fps_hz: float, n_tasks: int, robot_type: str, features: dict
) -> dict[str, Any]:
    return {
        "codebase_version": "v3.0",
        "robot_type": robot_type,
        "total_episodes": n_episodes,
        "total_frames": n_steps,
        "total_tasks": n_tasks,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps_hz,
        "splits": {"train": f"0:{n_episodes}"},
        "data_path": V3_DATA_PATH,
        "video_path": None,
        "features": features,
    }


def write_lerobot_v3_files(
    root: str | Path,
    data_tables: Sequence[Any],
    *,
    episode_index: NDArray[np.int64],
    lengths: NDArray[np.int64],
    task_index: NDArray[np.int64],
    tasks: Sequence[str],
    fps_hz: float,
    features: Mapping[str, Any],
    file_index: NDArray[np.int64] | None = None,
    robot_type: str = "unknown",
    stats: Mapping[str, Any] | None = None,
    write_episodes_index: bool = True,
    info_overrides: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a LeRobot v3.0 dataset from ready data tables, atomically.

    Everything goes into a temporary sibling directory that replaces ``root`` at the end, so
    a crash never leaves a half-written dataset.

    Parameters
    ----------
    root : path
        Destination directory; must not exist (or be empty) unless ``overwrite``.
    data_tables : sequence of pyarrow.Table
        ``data/chunk-000/file-XXX.parquet`` contents, in file order.
    episode_index, lengths, task_index : ndarray of shape (n_episodes,)
        Per episode, in the order the episodes' rows are stored.
    tasks : sequence of str
        Task strings; ``task_index`` indexes into it (``meta/tasks.parquet``).
    fps_hz : float
        Declared frame rate (``info.json`` ``fps``).
    features : mapping
        ``info.json`` ``features`` (see :func:`features_document`).
    file_index : ndarray of shape (n_episodes,), optional
        Data file of each episode; all 0 when absent.
    robot_type : str, default="unknown"
    stats : mapping, optional
        ``meta/stats.json`` content; not written when None.
    write_episodes_index : bool, default=True
        Write ``meta/episodes/chunk-000/file-000.parquet``.
    info_overrides : mapping, optional
        Keys replaced in ``meta/info.json``.
    overwrite : bool, default=False

    Returns
    -------
    Path
        ``root``.

    Raises
    ------
    DatasetError
        ``root`` exists and is not empty, and ``overwrite`` is False.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    if root.exists() and any(root.iterdir()) and not overwrite:
        raise DatasetError(f"{root} exists and is not empty; pass overwrite=True", path=root)
    lengths = np.asarray(lengths, dtype=np.int64)
    root.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{root.name}.", dir=root.parent))
    try:
        for number, table in enumerate(data_tables):
            path = staging / V3_DATA_PATH.format(chunk_index=0, file_index=number)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
        if write_episodes_index:
            episodes = {
                "episode_index": np.asarray(episode_index, dtype=np.int64),
                "tasks": pa.array([[tasks[t]] for t in task_index], type=pa.list_(pa.string())),
                "length": lengths,
            } | episode_index_columns(lengths, file_index=file_index)
            (staging / V3_EPISODES_FILE).parent.mkdir(parents=True)
            pq.write_table(pa.table(episodes), staging / V3_EPISODES_FILE)
        task_table = {"task_index": pa.array(range(len(tasks)), pa.int64()), "task": list(tasks)}
        pq.write_table(pa.table(task_table), staging / "meta/tasks.parquet")
        info = _info(
            lengths.size,
            int(lengths.sum()),
            fps_hz=fps_hz,
            n_tasks=len(tasks),
            robot_type=robot_type,
            features=dict(features),
        )
        write_json(staging / "meta/info.json", info | dict(info_overrides or {}))
        if stats is not None:
            write_json(staging / "meta/stats.json", dict(stats), indent=2)
        if root.exists():
            shutil.rmtree(root)
        os.replace(staging, root)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return root


def _median_rate_hz(batch: EpisodeBatch) -> float:
    dt = np.diff(batch.timestamp_s)
    inside = np.ones(dt.size, dtype=bool)
    inside[batch.offsets[1:-1] - 1] = False  # intervals that cross an episode boundary
    dt = dt[inside & (dt > 0)]
    return float(1.0 / np.median(dt)) if dt.size else 30.0


def write_lerobot_v3(
    batch: EpisodeBatch,
    root: str | Path,
    *,
    tasks: Sequence[str] = ("default task",),
    robot_type: str = "unknown",
    overwrite: bool = False,
) -> Path:
    """Write ``batch`` as a LeRobot v3.0 dataset at ``root``, atomically (one data file).

    Parameters
    ----------
    batch : EpisodeBatch
    root : path
        Destination directory; must not exist (or be empty) unless ``overwrite``.
    tasks : sequence of str
        Task strings; ``batch.task_index`` indexes into it (all 0 when absent).
    robot_type : str
    overwrite : bool, default=False

    Returns
    -------
    Path
        ``root``.

    Raises
    ------
    DatasetError
        ``root`` exists and is not empty, and ``overwrite`` is False.
    """
    lengths = batch.lengths
    task_index = (
        np.zeros(batch.n_episodes, dtype=np.int64) if batch.task_index is None else batch.task_index
    )
    data = frames_table(
        batch.action,
        batch.state,
        episode_index=np.repeat(batch.episode_index, lengths),
        frame_index=batch.step_in_episode,
        timestamp_s=batch.timestamp_s,
        task_index=np.repeat(task_index, lengths),
    )
    stats = {"action": feature_stats(batch.action)}
    if batch.state is not None:
        stats["observation.state"] = feature_stats(batch.state)
    return write_lerobot_v3_files(
        root,
        [data],
        episode_index=batch.episode_index,
        lengths=lengths,
        task_index=task_index,
        tasks=tasks,
        fps_hz=batch.fps_hz or _median_rate_hz(batch),
        features=features_document(
            batch.action_names, None if batch.state is None else batch.state_names
        ),
        robot_type=robot_type,
        stats=stats,
        overwrite=overwrite,
    )
