"""Where each LeRobot episode's camera video is: file paths and in-file time windows.

Metadata only: no frame is decoded and no video file is opened (a viewer decodes). LeRobot
declares cameras as ``features`` of ``dtype: "video"`` in ``meta/info.json`` and places them
with its ``video_path`` template:

- v2.1: one file per episode and camera,
  ``videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4``, where
  ``episode_chunk = episode_index // chunks_size``; the episode starts at 0 s in its file;
- v3.0: many episodes per file,
  ``videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4``; ``meta/episodes``
  holds per episode and camera ``videos/<key>/chunk_index``, ``…/file_index``,
  ``…/from_timestamp`` and ``…/to_timestamp`` (seconds in the file).

LeRobot reads the frame of a row at ``from_timestamp + timestamp`` (its ``timestamp`` column,
seconds since the episode's start); :class:`VideoClip` carries ``from_s`` for that rule.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["VideoClip", "VideoIndex", "read_video_index"]

_V21_TEMPLATE = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
_V30_TEMPLATE = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
_WINDOW = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")


@dataclass(frozen=True)
class VideoClip:
    """One camera's video of one episode.

    Attributes
    ----------
    camera : str
        Feature key, e.g. ``observation.images.cam_high``.
    episode_index : int
    path : Path or None
        The video file (None when the metadata does not place it).
    from_s : float
        Where the episode starts in the file, seconds (0 for v2.1).
    to_s : float or None
        Where it ends, seconds (None when not declared).
    shared : bool
        True when the file holds other episodes too (v3.0).
    problem : str
        Why the clip cannot be shown (missing file, no metadata); empty when it can be tried.
    """

    camera: str
    episode_index: int
    path: Path | None
    from_s: float = 0.0
    to_s: float | None = None
    shared: bool = False
    problem: str = ""


@dataclass(frozen=True)
class VideoIndex:
    """The cameras of a dataset and, for v3.0, every episode's window in its file.

    Attributes
    ----------
    root : Path
    layout : str
        ``v2.1``, ``v3.0`` or ``""`` (no video).
    cameras : tuple of str
        Feature keys of ``dtype: "video"``, in ``info.json`` order.
    fps_hz : dict of str to float
        Declared ``video.fps`` per camera (missing when not declared).
    windows : dict of str to ndarray
        v3.0 only: per camera an array (n_episodes_in_meta, 5) of episode_index, chunk_index,
        file_index, from_timestamp, to_timestamp (float64).
    problem : str
        Why ``meta/episodes`` could not be read (v3.0); every clip then carries it.
    """

    root: Path
    layout: str = ""
    cameras: tuple[str, ...] = ()
    template: str = ""
    chunks_size: int = 1000
    fps_hz: dict[str, float] = field(default_factory=dict)
    windows: dict[str, np.ndarray] = field(default_factory=dict)
    problem: str = ""

    def clips(self, episode_index: int) -> tuple[VideoClip, ...]:
        """One :class:`VideoClip` per camera for ``episode_index`` (empty without cameras)."""
        return tuple(self._clip(camera, int(episode_index)) for camera in self.cameras)

    def _clip(self, camera: str, episode_index: int) -> VideoClip:
        if self.layout == "v2.1":
            fields = {"episode_chunk": episode_index // max(self.chunks_size, 1)}
            fields |= {"video_key": camera, "episode_index": episode_index}
            return self._located(camera, episode_index, fields, 0.0, None, shared=False)
        if self.problem:
            return VideoClip(camera, episode_index, None, problem=self.problem)
        table = self.windows.get(camera)
        rows = np.flatnonzero(table[:, 0] == episode_index) if table is not None else ()
        if len(rows) == 0:
            why = f"meta/episodes has no videos/{camera}/from_timestamp for episode {episode_index}"
            return VideoClip(camera, episode_index, None, problem=why)
        _, chunk, file, from_s, to_s = table[rows[0]]
        fields = {"video_key": camera, "chunk_index": int(chunk), "file_index": int(file)}
        return self._located(camera, episode_index, fields, float(from_s), float(to_s), shared=True)

    def _located(
        self,
        camera: str,
        episode_index: int,
        fields: dict[str, Any],
        from_s: float,
        to_s: float | None,
        *,
        shared: bool,
    ) -> VideoClip:
        try:
            relative = self.template.format(**fields)
        except (KeyError, IndexError, ValueError) as err:
            why = f"info.json video_path {self.template!r} cannot be filled ({err})"
            return VideoClip(camera, episode_index, None, problem=why)
        path = self.root / relative
        problem = "" if path.is_file() else f"video file {relative} is missing"
        return VideoClip(camera, episode_index, path, from_s, to_s, shared, problem)


def _video_features(info: dict[str, Any]) -> tuple[tuple[str, ...], dict[str, float]]:
    features = info.get("features")
    if not isinstance(features, dict):
        return (), {}
    cameras = tuple(
        k for k, v in features.items() if isinstance(v, dict) and v.get("dtype") == "video"
    )
    fps = {}
    for camera in cameras:
        meta = features[camera].get("info") or features[camera].get("video_info") or {}
        value = meta.get("video.fps") if isinstance(meta, dict) else None
        if isinstance(value, int | float) and value > 0:
            fps[camera] = float(value)
    return cameras, fps


def _read_windows(root: Path, cameras: tuple[str, ...]) -> tuple[dict[str, np.ndarray], str]:
    """v3.0 per-camera windows from every ``meta/episodes/**/*.parquet`` (one read per file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    if not files:
        return {}, "meta/episodes/ holds no parquet file, so no episode can be placed in a video"
    parts: dict[str, list[np.ndarray]] = {c: [] for c in cameras}
    for file in files:
        try:
            names = set(pq.read_schema(file).names)
            wanted = [f"videos/{c}/{w}" for c in cameras for w in _WINDOW]
            table = pq.read_table(
                file, columns=["episode_index", *(n for n in wanted if n in names)]
            )
        except (pa.ArrowException, OSError, KeyError) as err:
            return {}, f"cannot read {file.relative_to(root).as_posix()} ({err})"
        episode = table.column("episode_index").to_numpy().astype(np.float64)
        for camera in cameras:
            columns = [f"videos/{camera}/{w}" for w in _WINDOW]
            if all(c in table.column_names for c in columns):
                values = [table.column(c).to_numpy(zero_copy_only=False) for c in columns]
                parts[camera].append(np.column_stack([episode, *values]).astype(np.float64))
    return {c: np.concatenate(p) for c, p in parts.items() if p}, ""


def read_video_index(path: str | os.PathLike[str]) -> VideoIndex:
    """The cameras of the LeRobot dataset at ``path`` and where each episode's video is.

    Never raises for a dataset without video, a non-LeRobot path or unreadable metadata: the
    index is then empty (no cameras) or its clips carry a ``problem``; the caller shows that
    as a note, the rest of the dataset is unaffected.

    Returns
    -------
    VideoIndex
    """
    root = Path(path)
    try:
        info = json.loads((root / "meta" / "info.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return VideoIndex(root)
    if not isinstance(info, dict):
        return VideoIndex(root)
    cameras, fps = _video_features(info)
    if not cameras:
        return VideoIndex(root)
    version = str(info.get("codebase_version", ""))
    layout = "v3.0" if version.startswith("v3") else "v2.1"
    template = info.get("video_path")
    if not isinstance(template, str) or not template:
        template = _V30_TEMPLATE if layout == "v3.0" else _V21_TEMPLATE
    chunks_size = info.get("chunks_size")
    chunks_size = int(chunks_size) if isinstance(chunks_size, int) and chunks_size > 0 else 1000
    windows, problem = _read_windows(root, cameras) if layout == "v3.0" else ({}, "")
    return VideoIndex(root, layout, cameras, template, chunks_size, fps, windows, problem)
