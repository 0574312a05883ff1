"""Helpers for watch tests: smooth synthetic episodes, faulty ones, and a fake clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from calibra_engine.faultinject import inject
from tests.formats.lerobot_fixtures import episode_table

FPS = 30.0
N_STEPS = 300


class FakeClock:
    """A monotonic clock the test advances by hand."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, seconds: float) -> None:
        self.now_s += seconds


def smooth_episode(seed: int, n_steps: int = N_STEPS, n_dims: int = 6) -> np.ndarray:
    """Smooth sinusoids (distinct per seed), float32 (n_steps, n_dims)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)[:, None]
    frequency = rng.uniform(0.5, 1.5, n_dims)
    phase = rng.uniform(0.0, 1.0, n_dims)
    return (np.sin(2 * np.pi * (t * frequency + phase)) * rng.uniform(0.2, 1.0, n_dims)).astype(
        np.float32
    )


def faulty_episode(kind: str, seed: int, twin: np.ndarray | None = None):
    """(action, timestamp_s) of a smooth episode with fault ``kind`` injected."""
    action = smooth_episode(seed)
    timestamp_s = np.arange(action.shape[0]) / FPS
    injected = inject(kind, action, timestamp_s, scale=np.ptp(action, axis=0), rng=seed, twin=twin)
    return injected.action, injected.timestamp_s


def write_v21_episode(root: Path, index: int, action: np.ndarray, timestamp_s=None) -> Path:
    """Write ``data/chunk-000/episode_{index:06d}.parquet`` (info.json must already exist)."""
    table = episode_table(action, None, episode_index=index, timestamp=timestamp_s, fps=FPS)
    path = root / "data" / "chunk-000" / f"episode_{index:06d}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path
