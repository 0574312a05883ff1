"""Experiment data: real datasets, the per-seed held-out split, and coreset selection per method.

Every method of one (dataset, seed) selects from the SAME eligible pool: the episodes left
after a seeded 20 % held-out split. The pool is audited once (the audit's reference scales
are measured on the pool only, never on held-out episodes) and ``plan_coreset`` ranks it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths

# short name -> path under the shared datasets folder
DATASETS = {
    "g1_inspire_lerobot": "g1_inspire_lerobot",
    "piper_act_pickplace": "piper_act_pickplace/dataset",
    "so101_bimanual_cloth": "so101_bimanual_cloth/dataset",
}
METHODS = (
    "random",
    "herding",
    "quality",
    "facility-location",
    "kcenter",
    "calibra",
    "diversity",
    "full",
)
HOLDOUT_RATE = 0.2
# fault kinds injected into the pool of the "+faults" variant: the ones that corrupt the
# (state, action) pairs a policy learns from (timestamp faults do not change the pairs)
POOL_FAULT_KINDS = (
    "jerk_spikes",
    "frozen_block",
    "zeroed_block",
    "near_duplicate",
    "exact_duplicate",
    "dead_dimension",
)
FAULTED_SUFFIX = "+faults"


def data_dir() -> Path:
    """The shared datasets folder (``CALIBRA_DATA_DIR``, default ``../shared/datasets``)."""
    root = Path(__file__).resolve().parents[2]
    return Path(os.environ.get("CALIBRA_DATA_DIR", root.parent / "shared" / "datasets"))


def load_real(name: str) -> EpisodeBatch:
    """Load a shared dataset by short name (``DATASETS``; ``+faults`` loads the clean one).

    Raises
    ------
    FileNotFoundError
        The dataset is not under :func:`data_dir`.
    """
    from calibra_engine.formats import load_dataset

    path = data_dir() / DATASETS[name.removesuffix(FAULTED_SUFFIX)]
    if not path.exists():
        raise FileNotFoundError(f"expected shared dataset at {path}; set CALIBRA_DATA_DIR")
    batch = load_dataset(path)
    if batch.state is None:
        raise ValueError(f"expected an observation.state column in {path}; found none")
    return batch


@dataclass(frozen=True)
class Split:
    """Episode positions of one seed's split: ``eligible`` for selection, ``heldout`` never."""

    eligible: NDArray[np.int64]
    heldout: NDArray[np.int64]


def split_episodes(n_episodes: int, *, seed: int, holdout_rate: float = HOLDOUT_RATE) -> Split:
    """Seeded held-out split: ``round(holdout_rate · n)`` episodes (at least 2) never eligible."""
    rng = np.random.default_rng([seed, 7])
    order = rng.permutation(n_episodes)
    n_heldout = max(2, round(holdout_rate * n_episodes))
    return Split(np.sort(order[n_heldout:]), np.sort(order[:n_heldout]))


def resample_to_length(batch: EpisodeBatch, n_steps: int) -> EpisodeBatch:
    """Every episode linearly resampled (over normalised time) to exactly ``n_steps`` steps.

    Used by the length-matched variant: afterwards no method can gain by picking long
    episodes, because every episode contributes the same number of (state, action) pairs.
    """
    target = np.linspace(0.0, 1.0, n_steps)
    actions, states = [], []
    for position in range(batch.n_episodes):
        rows = batch.episode_rows(position)
        source = np.linspace(0.0, 1.0, rows.stop - rows.start)
        for values, out in ((batch.action, actions), (batch.state, states)):
            block = values[rows].astype(np.float64)
            out.append(
                np.stack([np.interp(target, source, block[:, d]) for d in range(block.shape[1])], 1)
            )
    fps_hz = batch.fps_hz or 30.0
    return replace(
        batch,
        action=np.concatenate(actions).astype(np.float32),
        state=np.concatenate(states).astype(np.float32),
        timestamp_s=np.tile(np.arange(n_steps) / fps_hz, batch.n_episodes),
        offsets=offsets_from_lengths([n_steps] * batch.n_episodes),
        extras={},
    )


def inject_pool_faults(
    pool: EpisodeBatch,
    *,
    seed: int,
    rate: float = 0.2,
    kinds: tuple[str, ...] = POOL_FAULT_KINDS,
) -> tuple[EpisodeBatch, NDArray[np.int64]]:
    """Replace ``rate`` of the pool's episodes by faulty versions (``kinds`` in turn).

    Duplicates copy an earlier untouched episode's action AND state, so they are genuine
    copies. Returns the new pool and the injected positions.
    """
    from calibra_engine.faultinject import inject

    rng = np.random.default_rng([seed, 11])
    n_inject = max(len(kinds), round(rate * pool.n_episodes))
    chosen = np.sort(rng.choice(np.arange(1, pool.n_episodes), size=n_inject, replace=False))
    untouched = np.setdiff1d(np.arange(pool.n_episodes), chosen)
    q25, q75 = np.percentile(pool.action.astype(np.float64), [25, 75], axis=0)
    scale = np.where(q75 > q25, q75 - q25, 1.0)
    actions, states = [], []
    for position in range(pool.n_episodes):
        rows = pool.episode_rows(position)
        action, state = pool.action[rows], pool.state[rows]
        if position in chosen:
            kind = kinds[int(np.searchsorted(chosen, position)) % len(kinds)]
            twin_position = int(rng.choice(untouched[untouched < position]))
            twin_rows = pool.episode_rows(twin_position)
            twin = pool.action[twin_rows]
            result = inject(kind, action, pool.timestamp_s[rows], scale=scale, rng=rng, twin=twin)
            action = result.action
            if kind in ("near_duplicate", "exact_duplicate"):
                state = pool.state[twin_rows]
            elif action.shape[0] != state.shape[0]:
                state = state[: action.shape[0]]
        actions.append(np.asarray(action, dtype=np.float32))
        states.append(state)
    lengths = [a.shape[0] for a in actions]
    fps_hz = pool.fps_hz or 30.0
    faulted = replace(
        pool,
        action=np.concatenate(actions),
        state=np.concatenate(states),
        timestamp_s=np.concatenate([np.arange(n) / fps_hz for n in lengths]),
        offsets=offsets_from_lengths(lengths),
        extras={},
    )
    return faulted, chosen.astype(np.int64)


def select_episodes(
    pool: EpisodeBatch, report: object, method: str, *, keep: float, seed: int
) -> NDArray[np.int64]:
    """Pool positions ``method`` selects at retention ``keep`` (a fraction of the pool).

    ``full`` is every pool episode; the others are ``plan_coreset(strategy=method)``'s
    first ``n_for_keep(keep)`` (``calibra`` and ``quality`` may return fewer when the
    stage-1 filter leaves fewer clean episodes).
    """
    if method == "full":
        return np.arange(pool.n_episodes, dtype=np.int64)
    from calibra_engine.coreset.plan import n_for_keep, plan_coreset

    n_keep = n_for_keep(keep, pool.n_episodes)
    plan = plan_coreset(pool, report, strategy=method, seed=seed, max_rank=n_keep)
    return np.asarray(plan.selection(n_keep).selected, dtype=np.int64)


def length_selection_correlation(lengths: NDArray[np.int64], selected: NDArray[np.int64]) -> float:
    """Point-biserial correlation between "is selected" and episode length (NaN if undefined)."""
    chosen = np.zeros(lengths.size, dtype=np.float64)
    chosen[selected] = 1.0
    if chosen.min() == chosen.max() or lengths.min() == lengths.max():
        return float("nan")
    return float(np.corrcoef(chosen, lengths.astype(np.float64))[0, 1])
