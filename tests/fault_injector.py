"""Fault injector for detection-quality tests: copy a real dataset, inject known faults.

``inject_faults(batch, plan, rng)`` returns a new EpisodeBatch in which the episodes named in
``plan`` (position -> fault kind) are replaced by their faulty versions (see
``calibra_engine.faultinject``), plus the ground truth. Untouched episodes are bit-identical.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.faultinject import DETECTED_BY, FAULT_KINDS, inject_episodes

EXPECTED_FLAG = DETECTED_BY
assert set(EXPECTED_FLAG) == set(FAULT_KINDS)


@dataclass(frozen=True)
class InjectedDataset:
    batch: EpisodeBatch
    plan: dict[int, str]  # episode position -> fault kind
    twins: dict[int, int]  # duplicate position -> original position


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
    """Apply ``plan`` to a copy of ``batch`` (:func:`~calibra_engine.faultinject.inject_episodes`)."""
    copy = inject_episodes(batch, plan, twins, seed=seed * 1000).batch
    return InjectedDataset(copy, dict(plan), dict(twins))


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
