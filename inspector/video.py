"""Camera video on the traces' timeline: Rerun video assets plus one frame reference per row.

Python never decodes a frame: each video file is logged once as a static ``rr.AssetVideo``
(the viewer decodes it) and every row of the shown episode gets a ``VideoFrameReference`` on
the ``step`` timeline, so the video plays with the traces. The frame of row ``k`` is the one
LeRobot itself reads: the file's frame nearest to ``from_timestamp + (t_k - t_0)``, with the
presentation times read from the file's container (``read_frame_timestamps_nanos``, no decode).
A camera whose file is missing or unreadable becomes a note (``notes/video/<camera>``) and
never stops the other views.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.formats.lerobot.video import VideoClip, VideoIndex, read_video_index
from layouts.inspector import (
    camera_name,
    episode_root,
    video_asset_path,
    video_note_key,
    video_path,
)

__all__ = ["MAX_VIDEO_BYTES", "EpisodeVideos", "frame_times_ns", "video_index_for"]

STEP_TIMELINE = "step"
# the viewer holds a logged asset in memory; a file past this is shown as a note instead
MAX_VIDEO_BYTES = 1 << 30


def video_index_for(batch: EpisodeBatch) -> VideoIndex | None:
    """The camera index of ``batch``'s source when it is a LeRobot dataset, else None."""
    if batch.source.format != "lerobot":
        return None
    index = read_video_index(batch.source.path)
    return index if index.cameras else None


def frame_times_ns(
    file_times_ns: NDArray[np.int64],
    timestamp_s: NDArray[np.float64],
    *,
    from_s: float,
    fps_hz: float | None,
) -> tuple[NDArray[np.int64], int]:
    """Frame presentation time for every row, and how many rows fall past the video's end.

    Parameters
    ----------
    file_times_ns : ndarray of shape (n_frames,), int64
        Presentation times of every frame in the file, nanoseconds (sorted here).
    timestamp_s : ndarray of shape (n_rows,), float64
        The episode's row timestamps, seconds; a non-finite one is replaced by ``k / fps_hz``.
    from_s : float
        Where the episode starts in the file, seconds.
    fps_hz : float or None
        Row rate used for non-finite timestamps (30 Hz when unknown).

    Returns
    -------
    times_ns : ndarray of shape (n_rows,), int64
        The nearest frame's time for each row.
    n_past_end : int
        Rows whose wanted time lies more than one frame period after the last frame (they show
        the last frame): the video is shorter than the episode.
    """
    frames = np.sort(np.asarray(file_times_ns, dtype=np.int64))
    n_rows = timestamp_s.shape[0]
    rel_s = np.asarray(timestamp_s, dtype=np.float64) - timestamp_s[0]
    fallback = np.arange(n_rows) / (fps_hz or 30.0)
    rel_s = np.where(np.isfinite(rel_s), rel_s, fallback)
    wanted = np.round((from_s + rel_s) * 1e9).astype(np.int64)
    if frames.size == 1:
        return np.full(n_rows, frames[0], dtype=np.int64), int((wanted > frames[0]).sum())
    right = np.clip(np.searchsorted(frames, wanted), 1, frames.size - 1)
    left = right - 1
    nearest = np.where(wanted - frames[left] <= frames[right] - wanted, left, right)
    period = int(np.median(np.diff(frames)))
    n_past_end = int((wanted > frames[-1] + period).sum())
    return frames[nearest], n_past_end


@dataclass
class EpisodeVideos:
    """Logs the camera video of episodes into one recording; each file is logged once.

    Parameters
    ----------
    index : VideoIndex or None
        The dataset's cameras (None or no cameras: nothing is logged).
    """

    index: VideoIndex | None
    _assets: dict[str, tuple[str, NDArray[np.int64]] | str] = field(default_factory=dict)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Feature keys of the dataset's cameras."""
        return self.index.cameras if self.index is not None else ()

    def _asset(self, rec: rr.RecordingStream, clip: VideoClip) -> tuple[str, NDArray] | str:
        """(asset entity, frame times ns) of ``clip``'s file, logged once; or why it cannot be."""
        key = str(clip.path)
        if key in self._assets:
            return self._assets[key]
        relative = clip.path.relative_to(self.index.root).as_posix()
        try:
            size = os.path.getsize(clip.path)
            if size > MAX_VIDEO_BYTES:
                result: tuple[str, NDArray] | str = (
                    f"video file {relative} is {size / 2**30:.1f} GiB, more than the "
                    f"{MAX_VIDEO_BYTES / 2**30:.0f} GiB the inspector sends to the viewer"
                )
            else:
                asset = rr.AssetVideo(path=clip.path)
                times = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
                if times.size == 0:
                    raise ValueError("no video frames in the container")
                entity = video_asset_path(clip.camera, relative)
                rec.log(entity, asset, static=True)
                result = (entity, times)
        except Exception as err:  # rerun raises plain Exceptions for unreadable containers
            result = f"cannot read video file {relative} ({type(err).__name__}: {err})"
        self._assets[key] = result
        return result

    def log_episode(
        self, rec: rr.RecordingStream, batch: EpisodeBatch, position: int
    ) -> dict[str, str]:
        """Frame references of every camera for the episode at ``position``.

        Returns
        -------
        dict of str to str
            ``video/<camera>`` → why that camera is not shown, ``video/<camera>/caveat`` → a
            short caveat for its title; pass them to the blueprint as ``notes``.
        """
        notes: dict[str, str] = {}
        if self.index is None:
            return notes
        episode_index = int(batch.episode_index[position])
        rows = batch.episode_rows(position)
        timestamps = np.asarray(batch.timestamp_s[rows], dtype=np.float64)
        steps = np.arange(timestamps.shape[0], dtype=np.int64)
        for clip in self.index.clips(episode_index):
            key = video_note_key(clip.camera)
            name = camera_name(clip.camera)
            if clip.problem:
                notes[key] = f"No {name} video for episode {episode_index}: {clip.problem}."
                continue
            asset = self._asset(rec, clip)
            if isinstance(asset, str):
                notes[key] = f"No {name} video for episode {episode_index}: {asset}."
                continue
            entity, file_times = asset
            times, n_past_end = frame_times_ns(
                file_times, timestamps, from_s=clip.from_s, fps_hz=batch.fps_hz
            )
            target = video_path(episode_root(episode_index), clip.camera)
            rec.log(target, rr.VideoFrameReference.from_fields(video_reference=entity), static=True)
            rec.send_columns(
                target,
                indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=steps)],
                columns=rr.VideoFrameReference.columns_nanos(times),
            )
            if n_past_end:
                notes[f"{key}/caveat"] = f"video ends {n_past_end} rows early (last frame held)"
        return notes
