"""Training datasets of graded quality for the predictor study, and their measured outcomes.

Two sources, both deterministic from the dataset's name:

* ``synthetic``: the closed-loop 2-D tracking task of ``synthetic.py``, ``n`` demonstrations
  of which a fraction ``rate`` is corrupted (``mix="glitch"``: jerk spikes and 90-degree
  velocity discontinuities executed in the simulator) or replaced by near-duplicates of a
  few clean demos (``mix="duplicate"``: 1e-3 noise copies, so coverage shrinks). Outcome:
  closed-loop success rate over 100 uniform test starts.
* a shared real dataset (``data.DATASETS``): the seed-0 split's pool, optionally halved
  (``size=0.5``), with a fraction ``rate`` of its episodes replaced by faulty versions
  (``mix="smooth"``: jerk spikes only; ``mix="all"``: every pool fault kind in turn).
  Outcome: held-out action MSE on the clean held-out episodes; the study turns it into a
  success proxy relative to the clean full pool of the same dataset and policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from benchmarks.experiments import data, policies, synthetic
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths

MIXES = {
    "clean": (),
    "smooth": ("jerk_spikes",),
    "all": data.POOL_FAULT_KINDS,
}
N_TEST_STARTS = 100
POLICY_BATCH = {"bc_mlp": 256, "act": 128, "diffusion": 256}


@dataclass(frozen=True)
class GradedDataset:
    """One study dataset: ``source`` (``synthetic`` or a real short name), fault ``mix``/``rate``.

    ``size`` is the number of demonstrations (synthetic) or the kept fraction of the pool (real).
    """

    source: str
    mix: str
    rate: float
    size: float

    @property
    def name(self) -> str:
        """A stable id such as ``synthetic-n80-glitch0.40`` or ``g1_inspire_lerobot-all0.20-x0.5``."""
        if self.source == "synthetic":
            return f"synthetic-n{int(self.size)}-{self.mix}{self.rate:.2f}"
        return f"{self.source}-{self.mix}{self.rate:.2f}-x{self.size:g}"

    @property
    def dataset_class(self) -> str:
        """What the predictor is told produced the data (``sim`` or ``real``)."""
        return "sim" if self.source == "synthetic" else "real"


@dataclass(frozen=True)
class Built:
    """A study dataset's training batch and how to measure a policy trained on it."""

    train: EpisodeBatch
    heldout: policies.Episodes | None  # real data: clean held-out episodes
    reference_std: np.ndarray | None  # real data: per-dimension action std of the clean pool


def _synthetic_batch(n_demos: int, mix: str, rate: float, seed: int) -> EpisodeBatch:
    rng = np.random.default_rng([seed, 2025, n_demos, round(1000 * rate), len(mix)])
    n_bad = round(rate * n_demos)
    demos = [
        synthetic._demo(s, rng, corrupt=False)
        for s in synthetic.starts(n_demos - n_bad, rng, skewed=True)
    ]
    if mix == "glitch":
        demos += [
            synthetic._demo(s, rng, corrupt=True) for s in synthetic.starts(n_bad, rng, skewed=True)
        ]
    elif mix == "duplicate" and n_bad:
        originals = rng.choice(len(demos), size=max(1, n_bad // 5), replace=False)
        for i in range(n_bad):
            state, action = demos[int(originals[i % originals.size])]
            demos.append(
                (
                    state + rng.normal(0, 1e-3, state.shape),
                    action + rng.normal(0, 1e-3, action.shape),
                )
            )
    demos = [demos[i] for i in rng.permutation(len(demos))]
    lengths = [d[0].shape[0] for d in demos]
    return EpisodeBatch(
        action=np.concatenate([d[1] for d in demos]).astype(np.float32),
        state=np.concatenate([d[0] for d in demos]).astype(np.float32),
        timestamp_s=np.concatenate([np.arange(n) * synthetic.DT_S for n in lengths]),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(demos), dtype=np.int64),
        fps_hz=1.0 / synthetic.DT_S,
        action_names=("vx", "vy"),
        state_names=("x", "y"),
    )


def build(dataset: GradedDataset, *, seed: int = 0) -> Built:
    """The training batch of ``dataset`` (deterministic from its fields and ``seed``)."""
    if dataset.source == "synthetic":
        batch = _synthetic_batch(int(dataset.size), dataset.mix, dataset.rate, seed)
        return Built(batch, None, None)
    batch = data.load_real(dataset.source)
    split = data.split_episodes(batch.n_episodes, seed=seed)
    pool = batch.select(split.eligible)
    reference_std = np.asarray(pool.action, dtype=np.float64).std(axis=0)
    reference_std = np.where(reference_std > 1e-6, reference_std, 1.0)
    if dataset.size < 1:
        rng = np.random.default_rng([seed, 13])
        n_keep = max(4, round(dataset.size * pool.n_episodes))
        pool = pool.select(np.sort(rng.choice(pool.n_episodes, n_keep, replace=False)))
    if dataset.rate > 0:
        pool, _ = data.inject_pool_faults(
            pool, seed=seed, rate=dataset.rate, kinds=MIXES[dataset.mix]
        )
    heldout = _episodes(batch.select(split.heldout))
    return Built(pool, heldout, reference_std)


def _episodes(batch: EpisodeBatch) -> policies.Episodes:
    return policies.Episodes(
        np.asarray(batch.state, dtype=np.float32),
        np.asarray(batch.action, dtype=np.float32),
        np.asarray(batch.offsets, dtype=np.int64),
    )


def measure(built: Built, policy: str, *, n_gradient_steps: int, seed: int) -> float:
    """Train ``policy`` on ``built.train``; closed-loop success (synthetic) or held-out MSE (real).

    Chunk policies act closed-loop with the first action of each predicted chunk.
    """
    train = _episodes(built.train)
    trained = policies.train_policy(
        policy,
        train,
        n_gradient_steps=n_gradient_steps,
        seed=1000 * seed + policies.POLICIES.index(policy),
        config=policies.PolicyConfig(batch_size=POLICY_BATCH[policy]),
    )
    if built.heldout is None:
        starts = synthetic.starts(N_TEST_STARTS, np.random.default_rng([seed, 5]), skewed=False)
        success = synthetic.rollout_success(
            lambda p: policies.predict(trained, p, seed=seed)[:, 0, :], starts
        )
        return float(success.mean())
    return policies.heldout_mse(trained, built.heldout, reference_std=built.reference_std, stride=4)
