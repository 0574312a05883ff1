"""Write an EpisodeBatch as a LeRobot v3.0 dataset (data, episodes index, tasks, info, stats)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import DatasetError

__all__ = ["write_lerobot_v3"]


def _vector_feature(names: Sequence[str]) -> dict:
    return {"dtype": "float32", "shape": [len(names)], "names": list(names)}


def _scalar_feature(dtype: str) -> dict:
    return {"dtype": dtype, "shape": [1], "names": None}


def _stats(values: np.ndarray) -> dict[str, list]:
    values = values.astype(np.float64)
    with np.errstate(all="ignore"):
        return {
            "min": np.nanmin(values, axis=0).tolist(),
            "max": np.nanmax(values, axis=0).tolist(),
            "mean": np.nanmean(values, axis=0).tolist(),
            "std": np.nanstd(values, axis=0).tolist(),
            "count": [int(values.shape[0])],
        }


def _fixed_list(values: np.ndarray):
    import pyarrow as pa

    values = np.ascontiguousarray(values, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def _data_table(batch: EpisodeBatch, task_index: np.ndarray):
    import pyarrow as pa

    lengths = batch.lengths
    columns = {"action": _fixed_list(batch.action)}
    if batch.state is not None:
        columns["observation.state"] = _fixed_list(batch.state)
    columns["timestamp"] = pa.array(batch.timestamp_s.astype(np.float32))
    columns["frame_index"] = pa.array(batch.step_in_episode)
    columns["episode_index"] = pa.array(np.repeat(batch.episode_index, lengths))
    columns["index"] = pa.array(np.arange(batch.n_steps, dtype=np.int64))
    columns["task_index"] = pa.array(np.repeat(task_index, lengths))
    return pa.table(columns)


def _episodes_table(batch: EpisodeBatch, task_index: np.ndarray, tasks: Sequence[str]):
    import pyarrow as pa

    return pa.table(
        {
            "episode_index": pa.array(batch.episode_index),
            "tasks": pa.array([[tasks[t]] for t in task_index], type=pa.list_(pa.string())),
            "length": pa.array(batch.lengths),
            "data/chunk_index": pa.array(np.zeros(batch.n_episodes, dtype=np.int64)),
            "data/file_index": pa.array(np.zeros(batch.n_episodes, dtype=np.int64)),
            "dataset_from_index": pa.array(batch.offsets[:-1]),
            "dataset_to_index": pa.array(batch.offsets[1:]),
            "meta/episodes/chunk_index": pa.array(np.zeros(batch.n_episodes, dtype=np.int64)),
            "meta/episodes/file_index": pa.array(np.zeros(batch.n_episodes, dtype=np.int64)),
        }
    )


def _info(batch: EpisodeBatch, fps_hz: float, n_tasks: int, robot_type: str) -> dict:
    features = {"action": _vector_feature(batch.action_names)}
    if batch.state is not None:
        features["observation.state"] = _vector_feature(batch.state_names)
    features |= {
        "timestamp": _scalar_feature("float32"),
        "frame_index": _scalar_feature("int64"),
        "episode_index": _scalar_feature("int64"),
        "index": _scalar_feature("int64"),
        "task_index": _scalar_feature("int64"),
    }
    return {
        "codebase_version": "v3.0",
        "robot_type": robot_type,
        "total_episodes": batch.n_episodes,
        "total_frames": batch.n_steps,
        "total_tasks": n_tasks,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps_hz,
        "splits": {"train": f"0:{batch.n_episodes}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": features,
    }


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
    """Write ``batch`` as a LeRobot v3.0 dataset at ``root``, atomically.

    Everything is written into a temporary sibling directory that is renamed to ``root``
    at the end, so a crash never leaves a half-written dataset. Timestamps are stored as
    float32 seconds, as LeRobot does.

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
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    if root.exists() and any(root.iterdir()) and not overwrite:
        raise DatasetError(f"{root} exists and is not empty; pass overwrite=True", path=root)
    task_index = (
        np.zeros(batch.n_episodes, dtype=np.int64) if batch.task_index is None else batch.task_index
    )
    fps_hz = batch.fps_hz or _median_rate_hz(batch)
    root.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{root.name}.", dir=root.parent))
    try:
        (staging / "data/chunk-000").mkdir(parents=True)
        (staging / "meta/episodes/chunk-000").mkdir(parents=True)
        pq.write_table(_data_table(batch, task_index), staging / "data/chunk-000/file-000.parquet")
        pq.write_table(
            _episodes_table(batch, task_index, tasks),
            staging / "meta/episodes/chunk-000/file-000.parquet",
        )
        pq.write_table(
            pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": list(tasks)}),
            staging / "meta/tasks.parquet",
        )
        info = _info(batch, fps_hz, len(tasks), robot_type)
        (staging / "meta/info.json").write_text(json.dumps(info, indent=4) + "\n")
        stats = {"action": _stats(batch.action)}
        if batch.state is not None:
            stats["observation.state"] = _stats(batch.state)
        (staging / "meta/stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        if root.exists():
            shutil.rmtree(root)
        os.replace(staging, root)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return root
