"""A small synthetic camera for the demo dataset: the arm drawn from its own actions, as AV1 video.

``calibra inspect`` (no argument) opens the demo, so the demo carries one camera feature,
``observation.images.front``, in LeRobot v3.0's layout: every episode in one concatenated
file ``videos/observation.images.front/chunk-000/file-000.mp4`` and per-episode
``videos/observation.images.front/{chunk_index,file_index,from_timestamp,to_timestamp}``
columns in ``meta/episodes``. The camera runs at a constant :data:`CAMERA_FPS` (half the
data's 30 Hz, to keep the file small; each row shows the nearest frame) for each episode's
whole duration, as a real camera keeps recording when the robot's data stream drops rows;
frame ``j`` of an episode shows the action interpolated at ``j / CAMERA_FPS`` seconds.

The picture is a side view of a planar arm (shoulder lift and elbow from the action, the base
pan as a sway), the gripper a disc whose size follows its opening, on a teal background that
``tests/inspector/test_browser.py`` looks for to tell a decoded frame from a blank view.

Encoding needs PyAV (``pip install av``, SVT-AV1 encoder); only rebuilding the demo needs it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = [
    "BACKGROUND_RGB",
    "CAMERA",
    "CAMERA_FPS",
    "HEIGHT_PX",
    "WIDTH_PX",
    "add_camera",
    "render",
]

CAMERA = "observation.images.front"
CAMERA_FPS = 15
HEIGHT_PX, WIDTH_PX = 96, 128
BACKGROUND_RGB = (20, 120, 130)
_ARM_RGB = np.array([235, 235, 225], np.float32)
_GRIPPER_RGB = np.array([255, 150, 20], np.float32)
_RELATIVE = f"videos/{CAMERA}/chunk-000/file-000.mp4"


def _segment_distance(px: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of every pixel ``px`` (P, 2) to segments a→b (F, 2) → (F, P)."""
    ab = b - a
    t = ((px[None] - a[:, None]) * ab[:, None]).sum(-1) / np.maximum((ab**2).sum(-1), 1e-9)[:, None]
    closest = a[:, None] + np.clip(t, 0, 1)[..., None] * ab[:, None]
    return np.linalg.norm(px[None] - closest, axis=-1)


def render(action: np.ndarray) -> np.ndarray:
    """RGB frames (n_frames, HEIGHT_PX, WIDTH_PX, 3) uint8 of actions (n_frames, 7)."""
    action = np.nan_to_num(np.asarray(action, dtype=np.float32))
    ys, xs = np.mgrid[0:HEIGHT_PX, 0:WIDTH_PX]
    px = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32)
    frames = np.empty((action.shape[0], HEIGHT_PX * WIDTH_PX, 3), np.uint8)
    for start in range(0, action.shape[0], 256):  # bounded memory: 256 frames at a time
        a = action[start : start + 256]
        base = np.column_stack([WIDTH_PX / 2 + 18 * a[:, 0], np.full(len(a), HEIGHT_PX - 10.0)])
        upper = -np.pi / 2 + 0.9 * a[:, 1]
        elbow = base + 38 * np.column_stack([np.cos(upper), np.sin(upper)])
        fore = upper + 1.1 * a[:, 2] - 0.6
        tip = elbow + 30 * np.column_stack([np.cos(fore), np.sin(fore)])
        arm = np.minimum(_segment_distance(px, base, elbow), _segment_distance(px, elbow, tip))
        grip = np.linalg.norm(px[None] - tip[:, None], axis=-1) - (3 + 6 * a[:, 6:7])
        image = np.broadcast_to(np.array(BACKGROUND_RGB, np.float32), (len(a), px.shape[0], 3))
        image = np.where((arm < 2.5)[..., None], _ARM_RGB, image)
        image = np.where((grip < 0)[..., None], _GRIPPER_RGB, image)
        frames[start : start + len(a)] = image.astype(np.uint8)
    return frames.reshape(-1, HEIGHT_PX, WIDTH_PX, 3)


def _encode(frames: np.ndarray, path: Path, fps: int) -> None:
    try:
        import av
    except ImportError as err:
        raise SystemExit("rebuilding the demo video needs PyAV: pip install av") from err
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libsvtav1", rate=fps)
        stream.width, stream.height, stream.pix_fmt = WIDTH_PX, HEIGHT_PX, "yuv420p"
        # a keyframe every 8 frames: the web viewer (WebCodecs, software decode in headless
        # Chromium) showed no frame of files with 15+ frame GOPs; LeRobot itself uses g=2
        stream.options = {"crf": "56", "preset": "8", "g": "8"}
        for frame in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode())


def add_camera(
    out_dir: Path, actions: list[np.ndarray], times: list[np.ndarray], fps: float = CAMERA_FPS
) -> int:
    """Render, encode and declare the camera of the demo at ``out_dir``; returns bytes written.

    Parameters
    ----------
    actions : list of ndarray of shape (n_steps_i, 7)
    times : list of ndarray of shape (n_steps_i,)
        Each episode's row timestamps, seconds.
    fps : float
        Camera rate, frames per second.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    clips, windows, start_s = [], [], 0.0
    for action, t in zip(actions, times, strict=True):
        order = np.argsort(t, kind="stable")
        t_sorted = np.asarray(t, np.float64)[order] - float(np.min(t))
        n_frames = round(float(t_sorted[-1]) * fps) + 1
        at = np.arange(n_frames) / fps
        filled = np.nan_to_num(np.asarray(action, np.float64)[order])
        clips.append(np.column_stack([np.interp(at, t_sorted, filled[:, d]) for d in range(7)]))
        windows.append((start_s, start_s + n_frames / fps))
        start_s += n_frames / fps
    _encode(render(np.concatenate(clips)), out_dir / _RELATIVE, int(fps))
    info_path = out_dir / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    info["features"][CAMERA] = {
        "dtype": "video",
        "shape": [HEIGHT_PX, WIDTH_PX, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": HEIGHT_PX, "video.width": WIDTH_PX, "video.codec": "av1",
            "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": int(fps),
            "video.channels": 3, "has_audio": False,
        },
    }  # fmt: skip
    info_path.write_text(json.dumps(info, indent=4) + "\n")
    episodes = out_dir / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(episodes)
    n = table.num_rows
    table = table.append_column(f"videos/{CAMERA}/chunk_index", pa.array(np.zeros(n, np.int64)))
    table = table.append_column(f"videos/{CAMERA}/file_index", pa.array(np.zeros(n, np.int64)))
    table = table.append_column(
        f"videos/{CAMERA}/from_timestamp", pa.array([w[0] for w in windows], pa.float64())
    )
    table = table.append_column(
        f"videos/{CAMERA}/to_timestamp", pa.array([w[1] for w in windows], pa.float64())
    )
    pq.write_table(table, episodes)
    return (out_dir / _RELATIVE).stat().st_size
