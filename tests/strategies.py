"""Shared hypothesis strategies and builders for random :class:`EpisodeBatch` objects.

Strategies draw the *shape* (episode count, lengths, dims) and a seed through hypothesis and
build the arrays with a seeded numpy generator, so examples are cheap and reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = [
    "batch_from_episodes",
    "batch_scales",
    "episode_batches",
    "smooth_actions",
]


def batch_from_episodes(
    actions: Sequence[NDArray],
    *,
    timestamps_s: Sequence[NDArray] | None = None,
    fps_hz: float | None = 30.0,
    states: Sequence[NDArray] | None = None,
    extras: dict[str, Sequence[NDArray]] | None = None,
    action_names: Sequence[str] = (),
    episode_index: Sequence[int] | None = None,
) -> EpisodeBatch:
    """Build a batch from per-episode arrays (test helper; loops are fine here).

    ``actions[i]`` is (n_steps_i, d) or (n_steps_i,). Without ``timestamps_s`` the clock is
    synthesized from ``fps_hz`` (``timestamps_synthesized=True``).
    """
    actions = [np.asarray(a, dtype=np.float32).reshape(len(a), -1) for a in actions]
    lengths = [len(a) for a in actions]
    synthesized = timestamps_s is None
    if synthesized:
        rate_hz = fps_hz or 30.0
        timestamps_s = [np.arange(n, dtype=np.float64) / rate_hz for n in lengths]
    joined_extras = {
        name: np.concatenate([np.asarray(v).reshape(len(v), -1) for v in values])
        for name, values in (extras or {}).items()
    }
    return EpisodeBatch(
        action=np.concatenate(actions),
        state=None if states is None else np.concatenate(states).astype(np.float32),
        timestamp_s=np.concatenate([np.asarray(t, dtype=np.float64) for t in timestamps_s]),
        offsets=offsets_from_lengths(lengths),
        episode_index=(
            np.arange(len(actions)) if episode_index is None else np.asarray(episode_index)
        ),
        fps_hz=fps_hz,
        timestamps_synthesized=synthesized,
        action_names=tuple(action_names),
        extras=joined_extras,
    )


def batch_scales(batch: EpisodeBatch) -> DatasetScales:
    """``dataset_scales(batch)`` (kept as the tests' one entry point to the scales)."""
    return dataset_scales(batch)


def smooth_actions(
    rng: np.random.Generator, n_steps: int, n_dims: int, *, n_harmonics: int = 3
) -> NDArray[np.float64]:
    """A smooth-ish random trajectory (n_steps, n_dims): a few low-frequency sinusoids + offset.

    Each dim has its own amplitude (0.1–10) so per-dim scaling matters; periods are at least
    ~40 steps so step differences are small relative to the range.
    """
    phase = np.linspace(0.0, 1.0, n_steps)[:, None]
    out = rng.normal(0.0, 1.0, size=(1, n_dims))
    amplitude = 10.0 ** rng.uniform(-1.0, 1.0, size=(1, n_dims))
    n_cycles_max = max(1.0, n_steps / 40.0)
    for _ in range(n_harmonics):
        cycles = rng.uniform(0.2, n_cycles_max, size=(1, n_dims))
        offset = rng.uniform(0.0, 2 * np.pi, size=(1, n_dims))
        out = out + amplitude * rng.uniform(0.2, 1.0) * np.sin(2 * np.pi * cycles * phase + offset)
    return out


@st.composite
def episode_batches(
    draw: st.DrawFn,
    min_episodes: int = 1,
    max_episodes: int = 8,
    min_length: int = 1,
    max_length: int = 60,
    n_dims: int | None = None,
    *,
    fps_hz: float | None = 30.0,
    jitter_rate: float = 0.0,
    with_state: bool = False,
    with_gripper: bool = False,
    non_finite: bool = False,
) -> EpisodeBatch:
    """Strategy for random batches of smooth-ish episodes.

    Parameters
    ----------
    min_episodes, max_episodes : int
        Episode count range.
    min_length, max_length : int
        Steps per episode range (each episode draws its own length).
    n_dims : int or None
        Action dims; None draws 1..4.
    fps_hz : float or None
        Declared rate; the clock runs at this rate (30 Hz when None).
    jitter_rate : float
        When > 0, real (not synthesized) timestamps with Δt = dt·(1 + jitter_rate·N(0,1)),
        clipped to stay positive.
    with_state : bool
        Add a state column (a smoothed copy of the action plus noise).
    with_gripper : bool
        Add ``extras["gripper"]``: a 0/1 square wave with random switch points, lightly noisy.
    non_finite : bool
        Sprinkle a few NaN/inf values into the action.
    """
    n_episodes = draw(st.integers(min_episodes, max_episodes))
    lengths = draw(
        st.lists(st.integers(min_length, max_length), min_size=n_episodes, max_size=n_episodes)
    )
    dims = n_dims if n_dims is not None else draw(st.integers(1, 4))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    actions = [smooth_actions(rng, n, dims) for n in lengths]
    dt_s = 1.0 / (fps_hz or 30.0)
    timestamps = None
    if jitter_rate > 0:
        timestamps = []
        for n in lengths:
            noise = jitter_rate * rng.normal(size=max(n - 1, 0))
            intervals = dt_s * np.clip(1.0 + noise, 0.05, None)
            timestamps.append(np.concatenate([[0.0], np.cumsum(intervals)]))
    if non_finite:
        for a in actions:
            n_bad = rng.integers(0, max(1, a.size // 20) + 1)
            a.flat[rng.integers(0, a.size, size=n_bad)] = rng.choice([np.nan, np.inf, -np.inf])
    states = None
    if with_state:
        clean = [np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0) for a in actions]
        states = [a + 0.01 * rng.normal(size=a.shape) for a in clean]
    extras = None
    if with_gripper:
        grips = []
        for n in lengths:
            switches = np.sort(rng.integers(0, n, size=rng.integers(0, 4)))
            level = (np.searchsorted(switches, np.arange(n), side="right") % 2).astype(float)
            grips.append(level + 0.02 * rng.normal(size=n))
        extras = {"gripper": grips}
    return batch_from_episodes(
        actions,
        timestamps_s=timestamps,
        fps_hz=fps_hz,
        states=states,
        extras=extras,
        episode_index=np.arange(n_episodes) * 2 + 3,  # gaps on purpose: index != position
    )
