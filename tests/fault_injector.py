"""Fault injector for detection-quality tests: copy a real dataset, inject known faults.

``inject_faults(batch, plan, rng)`` returns a new EpisodeBatch in which the episodes named in
``plan`` (position -> fault kind) are replaced by their faulty versions (see
``calibra_engine.faultinject``), plus the ground truth. Untouched episodes are bit-identical.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.faultinject import DETECTED_BY, FAULT_KINDS, inject

EXPECTED_FLAG = DETECTED_BY
assert set(EXPECTED_FLAG) == set(FAULT_KINDS)


@dataclass(frozen=True)
class InjectedDataset:
    batch: EpisodeBatch
    plan: dict[int, str]  # episode position -> fault kind
    twins: dict[int, int]  # duplicate position -> original position


def _range_scale(action: np.ndarray) -> np.ndarray:
    q25, q75 = np.nanpercentile(action.astype(np.float64), [25, 75], axis=0)
    iqr = q75 - q25
    return np.where(iqr > 0, iqr, 1.0)


def plan_injections(
    candidates: np.ndarray, *, per_kind: int, rng: np.random.Generator
) -> tuple[dict[int, str], dict[int, int]]:
    """Assign ``per_kind`` episodes per fault kind among ``candidates`` (positions).

    Duplicates copy an untouched episode at an EARLIER position, so the original keeps
    its verdict (only the later episode of a pair is flagged).
    """
    chosen = rng.choice(candidates, size=per_kind * len(FAULT_KINDS), replace=False)
    plan = {int(p): kind for p, kind in zip(chosen, np.repeat(FAULT_KINDS, per_kind), strict=True)}
    untouched = np.setdiff1d(candidates, chosen)
    twins = {}
    for position, kind in plan.items():
        if kind in ("near_duplicate", "exact_duplicate"):
            earlier = untouched[untouched < position]
            if earlier.size == 0:
                raise ValueError(f"no untouched episode before position {position} to copy")
            twins[position] = int(rng.choice(earlier))
    return plan, twins


def inject_faults(
    batch: EpisodeBatch, plan: dict[int, str], twins: dict[int, int], *, seed: int = 0
) -> InjectedDataset:
    """Apply ``plan`` to a copy of ``batch``."""
    scale = _range_scale(batch.action)
    actions, times, states = [], [], []
    for position in range(batch.n_episodes):
        rows = batch.episode_rows(position)
        action, time = batch.action[rows], batch.timestamp_s[rows]
        state = None if batch.state is None else batch.state[rows]
        kind = plan.get(position)
        if kind is not None:
            twin = batch.action[batch.episode_rows(twins[position])] if position in twins else None
            result = inject(kind, action, time, scale=scale, rng=seed * 1000 + position, twin=twin)
            if state is not None and result.action.shape[0] != action.shape[0]:
                state = _resize_state(batch, position, twins, kind, result.action.shape[0])
            action, time = result.action, result.timestamp_s
        actions.append(action)
        times.append(time)
        states.append(state)
    new = replace(
        batch,
        action=np.concatenate(actions),
        timestamp_s=np.concatenate(times),
        state=None if batch.state is None else np.concatenate(states),
        offsets=offsets_from_lengths([a.shape[0] for a in actions]),
        extras={},
    )
    return InjectedDataset(new, dict(plan), dict(twins))


def _resize_state(
    batch: EpisodeBatch, position: int, twins: dict[int, int], kind: str, n_steps: int
) -> np.ndarray:
    source = twins.get(position, position)
    state = batch.state[batch.episode_rows(source)]
    if kind == "dropped_frames" or state.shape[0] < n_steps:
        idx = np.linspace(0, state.shape[0] - 1, n_steps).round().astype(int)
        return state[idx]
    return state[:n_steps]


def _lerp(values: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(target, source, values[:, d]) for d in range(values.shape[1])], 1)


def resample_episodes(batch: EpisodeBatch, positions: np.ndarray, n_steps: int) -> EpisodeBatch:
    """Linearly resample the chosen episodes to ``n_steps`` each, timestamps at the nominal rate."""
    fps_hz = batch.fps_hz or 30.0
    actions, states = [], []
    target = np.linspace(0.0, 1.0, n_steps)
    for position in positions:
        rows = batch.episode_rows(int(position))
        source = np.linspace(0.0, 1.0, rows.stop - rows.start)
        actions.append(_lerp(batch.action[rows], source, target))
        if batch.state is not None:
            states.append(_lerp(batch.state[rows], source, target))
    return replace(
        batch,
        action=np.concatenate(actions).astype(np.float32),
        state=np.concatenate(states).astype(np.float32) if states else None,
        timestamp_s=np.tile(np.arange(n_steps) / fps_hz, len(positions)),
        offsets=offsets_from_lengths([n_steps] * len(positions)),
        episode_index=batch.episode_index[positions],
        task_index=None if batch.task_index is None else batch.task_index[positions],
        extras={},
    )
