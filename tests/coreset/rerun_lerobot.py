"""What Rerun's own LeRobot reader sees in an exported dataset (the export must load there)."""

from __future__ import annotations

import numpy as np


def rerun_actions(reader, episode: int) -> np.ndarray:
    """The ``/action`` scalars Rerun's LeRobot reader streams for ``episode``, by frame."""
    chunks = [
        c
        for c in reader.stream(episode, video_mode="skip")
        if c.entity_path == "/action" and not c.is_static
    ]
    # the frame timeline when the dataset has frame_index, else its first (time) timeline
    names = chunks[0].timeline_names
    timeline = "frame_index" if "frame_index" in names else sorted(names)[0]
    chunks = [c.to_record_batch() for c in chunks]
    frames = np.concatenate([b.column(timeline).to_numpy() for b in chunks])
    values = np.concatenate([np.array(b.column("Scalars:scalars").to_pylist()) for b in chunks])
    return values[np.argsort(frames, kind="stable")]


def episode_actions(batch, position: int) -> np.ndarray:
    return batch.action[batch.offsets[position] : batch.offsets[position + 1]]
