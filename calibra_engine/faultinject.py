"""Fault injection: the faults users hit, reproduced on one episode's arrays (for demos and tests).

Each function takes one episode (``action`` of shape (n_steps, d) and ``timestamp_s`` of
shape (n_steps,)) and returns new arrays plus the affected step range; inputs are never
modified. Magnitudes are relative to ``scale`` (per-dimension typical range), so the same
injector works on radians and on raw servo ticks.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.registry import detecting_flags
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths

__all__ = [
    "DETECTED_BY",
    "FAULT_KINDS",
    "Injected",
    "InjectedBatch",
    "fault_scale",
    "inject",
    "inject_episodes",
]

FAULT_KINDS = (
    "jerk_spikes",
    "small_jerk_spikes",
    "dropped_frames",
    "timestamp_jitter",
    "frozen_block",
    "zeroed_block",
    "near_duplicate",
    "exact_duplicate",
    "truncation",
    "nan_values",
    "dead_dimension",
)


# fault kind -> the audit flag kinds any of which detects it (the first is the specific one).
# A truncated episode is always short; whether it is also "truncated" (ends far from the usual
# end state, or mid-motion) depends on how much the dataset's endings vary.
# small_jerk_spikes are jerk spikes of another size: the registry's jerk_spikes flags detect them
_SAME_DETECTION = {"small_jerk_spikes": "jerk_spikes"}
DETECTED_BY = {  # audit/registry.py
    kind: detecting_flags(_SAME_DETECTION.get(kind, kind)) for kind in FAULT_KINDS
}


@dataclass(frozen=True)
class Injected:
    """An injected episode: new arrays and where the fault is (start, stop steps)."""

    action: NDArray[np.float32]
    timestamp_s: NDArray[np.float64]
    steps: tuple[int, int]
    kind: str


def _rounding(a: NDArray) -> NDArray[np.float64]:
    """Per-dim float32 rounding floor: changes this small are not motion (metrics.scales)."""
    from calibra_engine.metrics.scales import noise_floor

    return noise_floor(a)


def _moving_dims(a: NDArray) -> NDArray[np.int64]:
    """Dims whose range exceeds float32 rounding (all dims when none does)."""
    moving = np.flatnonzero(np.ptp(a.astype(np.float64), axis=0) > _rounding(a))
    return moving if moving.size else np.arange(a.shape[1])


def _jerk_spikes(a, t, rng, scale, twin):
    """Three spikes of half the dim's range on moving dims (a still dim's "range" is rounding)."""
    n = a.shape[0]
    n_spikes = 3
    rows = rng.choice(np.arange(5, n - 5), size=n_spikes, replace=False)
    moving = _moving_dims(a)  # where every dim moves, the same draws as before
    dims = moving[rng.integers(0, moving.size, size=n_spikes)]
    signs = rng.choice([-1.0, 1.0], size=n_spikes)
    a = a.copy()
    a[rows, dims] += (signs * 0.5 * scale[dims]).astype(a.dtype)
    return a, t, (int(rows.min()), int(rows.max()) + 1)


def _small_jerk_spikes(a, t, rng, scale, twin):
    """Three impulses of 3x the episode's own largest step, on its least-moving moving dim."""
    n = a.shape[0]
    steps = np.abs(np.diff(a.astype(np.float64), axis=0))
    largest = steps.max(axis=0)
    moving = np.flatnonzero(largest > _rounding(a))
    if moving.size == 0:
        return _jerk_spikes(a, t, rng, scale, twin)
    relative = np.ptp(a[:, moving].astype(np.float64), axis=0) / scale[moving]
    dim = int(moving[np.argmin(relative)])
    rows = rng.choice(np.arange(5, n - 5), size=3, replace=False)
    signs = rng.choice([-1.0, 1.0], size=3)
    a = a.copy()
    a[rows, dim] += (signs * 3.0 * largest[dim]).astype(a.dtype)
    return a, t, (int(rows.min()), int(rows.max()) + 1)


def _dropped_frames(a, t, rng, scale, twin):
    n = a.shape[0]
    n_drop = int(rng.integers(5, 16))
    start = int(rng.integers(n // 4, n - n // 4 - n_drop))
    keep = np.r_[0:start, start + n_drop : n]
    return a[keep], t[keep], (start - 1, start + 1)


def _timestamp_jitter(a, t, rng, scale, twin):
    dt = np.median(np.diff(t))
    steps = np.clip(dt + rng.normal(0.0, 0.3 * dt, size=t.size - 1), 0.05 * dt, None)
    jittered = t[0] + np.concatenate([[0.0], np.cumsum(steps)])
    return a, jittered, (0, a.shape[0])


def _block(n: int, rng: np.random.Generator, low: float, high: float) -> tuple[int, int]:
    length = max(2, round(n * rng.uniform(low, high)))
    start = int(rng.integers(n // 10, n - length - n // 10 + 1))
    return start, start + length


def _frozen_block(a, t, rng, scale, twin):
    start, stop = _block(a.shape[0], rng, 0.2, 0.4)
    a = a.copy()
    a[start:stop] = a[start]
    return a, t, (start, stop)


def _zeroed_block(a, t, rng, scale, twin):
    start, stop = _block(a.shape[0], rng, 0.1, 0.2)
    a = a.copy()
    a[start:stop] = 0.0
    return a, t, (start, stop)


def _near_duplicate(a, t, rng, scale, twin):
    noise = rng.normal(0.0, 0.002, size=twin.shape) * scale
    return (twin + noise).astype(np.float32), t[: twin.shape[0]], (0, twin.shape[0])


def _exact_duplicate(a, t, rng, scale, twin):
    return twin.copy(), t[: twin.shape[0]], (0, twin.shape[0])


def _truncation(a, t, rng, scale, twin):
    n_keep = max(3, round(a.shape[0] * rng.uniform(0.15, 0.25)))
    return a[:n_keep], t[:n_keep], (n_keep - 1, n_keep)


def _nan_values(a, t, rng, scale, twin):
    a = a.copy()
    rows = rng.choice(a.shape[0], size=3, replace=False)
    a[rows, rng.integers(0, a.shape[1], size=3)] = np.nan
    return a, t, (int(rows.min()), int(rows.max()) + 1)


def _dead_dimension(a, t, rng, scale, twin):
    moving = np.flatnonzero(np.ptp(a.astype(np.float64), axis=0) > _rounding(a))
    dim = int(rng.choice(moving)) if moving.size else 0
    a = a.copy()
    a[:, dim] = a[0, dim]
    return a, t, (0, a.shape[0])


_INJECTORS = {
    "jerk_spikes": _jerk_spikes,
    "small_jerk_spikes": _small_jerk_spikes,
    "dropped_frames": _dropped_frames,
    "timestamp_jitter": _timestamp_jitter,
    "frozen_block": _frozen_block,
    "zeroed_block": _zeroed_block,
    "near_duplicate": _near_duplicate,
    "exact_duplicate": _exact_duplicate,
    "truncation": _truncation,
    "nan_values": _nan_values,
    "dead_dimension": _dead_dimension,
}


def inject(
    kind: str,
    action: NDArray,
    timestamp_s: NDArray[np.float64],
    *,
    scale: NDArray[np.float64],
    rng: np.random.Generator | int = 0,
    twin: NDArray | None = None,
) -> Injected:
    """Inject one fault of ``kind`` into one episode.

    Parameters
    ----------
    kind : str
        One of :data:`FAULT_KINDS`.
    action : ndarray of shape (n_steps, d)
    timestamp_s : ndarray of shape (n_steps,)
    scale : ndarray of shape (d,)
        Typical per-dimension range (e.g. the dataset's interquartile range); spikes are
        0.5 of it, near-duplicate noise 0.2% of it. ``small_jerk_spikes`` are 3x the
        episode's own largest step on the dim that moves least relative to ``scale``.
    rng : Generator or int, default=0
    twin : ndarray of shape (m, d), optional
        The episode to copy for ``near_duplicate`` / ``exact_duplicate``.

    Returns
    -------
    Injected
    """
    if kind not in _INJECTORS:
        raise ValueError(f"unknown fault kind '{kind}'; expected one of {', '.join(FAULT_KINDS)}")
    if kind in ("near_duplicate", "exact_duplicate") and twin is None:
        raise ValueError(f"fault kind '{kind}' needs the twin episode to copy")
    rng = np.random.default_rng(rng)
    action = np.asarray(action, dtype=np.float32)
    timestamp_s = np.asarray(timestamp_s, dtype=np.float64)
    scale = np.asarray(scale, dtype=np.float64)
    if kind in ("near_duplicate", "exact_duplicate") and timestamp_s.size < len(twin):
        dt = float(np.median(np.diff(timestamp_s))) if timestamp_s.size > 1 else 1 / 30
        timestamp_s = timestamp_s[0] + dt * np.arange(len(twin))
    new_action, new_time, steps = _INJECTORS[kind](action, timestamp_s, rng, scale, twin)
    return Injected(
        np.asarray(new_action, np.float32), np.asarray(new_time, np.float64), steps, kind
    )


def fault_scale(action: NDArray) -> NDArray[np.float64]:
    """Per-dim fault size unit: the IQR, else the full range (a still dim gets still-sized
    faults), else 1; shape (d,)."""
    values = np.asarray(action, dtype=np.float64)
    q25, q75 = np.nanpercentile(values, [25, 75], axis=0)
    full = np.nanmax(values, axis=0) - np.nanmin(values, axis=0)
    return np.where(q75 > q25, q75 - q25, np.where(full > 0, full, 1.0))


@dataclass(frozen=True)
class InjectedBatch:
    """A copy of a batch with faults injected.

    Attributes
    ----------
    batch : EpisodeBatch
        Untouched episodes are bit-identical to the source's (state and extras too).
    injected : dict of int to Injected
        Per faulted episode position, what :func:`inject` did (its ``steps`` are in the
        new episode's step numbers).
    """

    batch: EpisodeBatch
    injected: dict[int, Injected]


def inject_episodes(
    batch: EpisodeBatch, plan: dict[int, str], twins: dict[int, int], *, seed: int = 0
) -> InjectedBatch:
    """Inject ``plan`` (episode position -> fault kind) into a copy of ``batch``.

    Episode ``p`` draws its fault from ``seed + p``; a duplicate copies ``twins[p]``'s
    action, state and extras. A fault that changes the length changes those columns with it:
    truncation cuts them, dropped frames resample them to the new length, a copy of another
    length takes its source's. Sizes are relative to
    :func:`fault_scale` of the batch's actions.

    Parameters
    ----------
    batch : EpisodeBatch
    plan : dict of int to str
        Kinds from :data:`FAULT_KINDS`.
    twins : dict of int to int
        For every duplicate in ``plan``, the position it copies.
    seed : int, default=0

    Returns
    -------
    InjectedBatch
    """
    scale = fault_scale(batch.action)
    # the other per-step columns, fitted to each new length: the state (key None) and extras
    columns: dict[str | None, NDArray] = {name: np.asarray(v) for name, v in batch.extras.items()}
    if batch.state is not None:
        columns[None] = batch.state
    actions, times, injected = [], [], {}
    parts: dict[str | None, list[NDArray]] = {name: [] for name in columns}
    for position in range(batch.n_episodes):  # loop over episodes: a test/demo helper
        rows = batch.episode_rows(position)
        action, time_s = batch.action[rows], batch.timestamp_s[rows]
        kind = plan.get(position)
        result = None
        if kind is not None:
            twin = batch.action[batch.episode_rows(twins[position])] if position in twins else None
            result = inject(kind, action, time_s, scale=scale, rng=seed + position, twin=twin)
            injected[position] = result
        for name, values in columns.items():
            own = values[rows]
            if result is not None and result.action.shape[0] != action.shape[0]:
                source = values[batch.episode_rows(twins.get(position, position))]
                own = _resized(source, kind, result.action.shape[0])
            parts[name].append(own)
        actions.append(action if result is None else result.action)
        times.append(time_s if result is None else result.timestamp_s)
    joined = {name: np.concatenate(values) for name, values in parts.items()}
    copy = replace(
        batch,
        action=np.concatenate(actions),
        timestamp_s=np.concatenate(times),
        state=joined.pop(None, None),
        offsets=offsets_from_lengths([a.shape[0] for a in actions]),
        extras=joined,
    )
    return InjectedBatch(copy, injected)


def _resized(values: NDArray, kind: str, n_steps: int) -> NDArray:
    """A per-step column of the source episode fitted to ``n_steps`` (see inject_episodes)."""
    if kind == "dropped_frames" or values.shape[0] < n_steps:
        return values[np.linspace(0, values.shape[0] - 1, n_steps).round().astype(int)]
    return values[:n_steps]
