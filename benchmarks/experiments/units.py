"""Experiment units: one (dataset, variant, seed) → raw records for every method, policy and schedule.

A unit is the paired block of the design: one held-out split, one audited pool, every method
selecting from it, and every policy trained from the same initial weights on each selection.
Units are independent, so ``run.py`` farms them out to worker processes.

Training-budget schedules (both reported):

* ``fixed_steps``: every method gets ``steps[policy]`` gradient steps (small subsets are not
  simply undertrained; compute saved 0);
* ``fixed_epochs``: the same number of epochs as Full, i.e. ``steps[policy] · n_subset_steps /
  n_pool_steps`` gradient steps (compute saved = 1 − that / ``steps[policy]``, about
  1 − retention when the selected episodes have average length).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from benchmarks.experiments import data, policies, synthetic

SCHEDULES = ("fixed_steps", "fixed_epochs")
POLICY_BATCH = {"bc_mlp": 256, "act": 128, "diffusion": 256}
_CACHE: dict[str, object] = {}


@dataclass(frozen=True)
class Unit:
    """One paired block: ``experiment`` in {table1, sweep, synthetic}."""

    experiment: str
    dataset: str
    variant: str  # clean | length_matched | faults
    seed: int
    methods: tuple[str, ...]
    keeps: tuple[float, ...]
    policies: tuple[str, ...]
    steps: dict = field(hash=False)
    eval_stride: int = 2
    n_test_starts: int = 100


def _episodes(batch: object) -> policies.Episodes:
    return policies.Episodes(
        np.asarray(batch.state, dtype=np.float32),
        np.asarray(batch.action, dtype=np.float32),
        np.asarray(batch.offsets, dtype=np.int64),
    )


def _gradient_steps(unit: Unit, policy: str, schedule: str, n_subset: int, n_pool: int) -> int:
    budget = int(unit.steps[policy])
    if schedule == "fixed_steps":
        return budget
    return max(1, round(budget * n_subset / n_pool))


def _train_seed(seed: int, policy: str) -> int:
    return 1000 * seed + policies.POLICIES.index(policy)


def _load(unit: Unit) -> object:
    key = f"{unit.dataset}/{unit.variant}"
    if key not in _CACHE:
        batch = data.load_real(unit.dataset)
        if unit.variant == "length_matched":
            batch = data.resample_to_length(batch, int(np.median(batch.lengths)))
        _CACHE[key] = batch
    return _CACHE[key]


def run_real_unit(unit: Unit) -> list[dict]:
    """Raw records of one real-data unit (held-out action MSE per method/policy/schedule)."""
    from calibra_engine.audit import audit_batch

    batch = _load(unit)
    split = data.split_episodes(batch.n_episodes, seed=unit.seed)
    pool = batch.select(split.eligible)
    heldout = _episodes(batch.select(split.heldout))
    reference_std = np.asarray(pool.action, dtype=np.float64).std(axis=0)
    reference_std = np.where(reference_std > 1e-6, reference_std, 1.0)
    injected = np.zeros(0, dtype=np.int64)
    if unit.variant == "faults":
        pool, injected = data.inject_pool_faults(pool, seed=unit.seed)
    report = audit_batch(pool, dataset_metrics=False)
    pool_episodes = _episodes(pool)
    records, done = [], {}
    for keep in unit.keeps:
        for method in unit.methods:
            selected = data.select_episodes(pool, report, method, keep=keep, seed=unit.seed)
            subset = _episodes(pool.select(selected))
            base = {
                "experiment": unit.experiment,
                "dataset": unit.dataset,
                "variant": unit.variant,
                "seed": unit.seed,
                "method": method,
                "keep": 1.0 if method == "full" else keep,
                "n_pool_episodes": pool.n_episodes,
                "n_selected_episodes": int(selected.size),
                "n_selected_steps": subset.n_steps,
                "n_pool_steps": int(pool.n_steps),
                "length_selection_corr": data.length_selection_correlation(pool.lengths, selected),
                "n_faulty_selected": int(np.isin(selected, injected).sum()),
            }
            for policy in unit.policies:
                for schedule in SCHEDULES:
                    n_grad = _gradient_steps(unit, policy, schedule, subset.n_steps, pool.n_steps)
                    key = (method, policy, n_grad, tuple(selected.tolist()))
                    if key not in done:
                        trained = policies.train_policy(
                            policy,
                            subset,
                            n_gradient_steps=n_grad,
                            seed=_train_seed(unit.seed, policy),
                            config=policies.PolicyConfig(batch_size=POLICY_BATCH[policy]),
                            normalization=pool_episodes,
                        )
                        done[key] = policies.heldout_mse(
                            trained, heldout, reference_std=reference_std, stride=unit.eval_stride
                        )
                    records.append(
                        base
                        | {
                            "policy": policy,
                            "schedule": schedule,
                            "n_gradient_steps": n_grad,
                            "compute_saved": 1.0 - n_grad / int(unit.steps[policy]),
                            "heldout_mse": done[key],
                        }
                    )
    return records


def run_synthetic_unit(unit: Unit) -> list[dict]:
    """Raw records of one synthetic seed: closed-loop success rate per condition and schedule."""
    from calibra_engine.audit import audit_batch

    demos = synthetic.make_demos(unit.seed)
    batch = demos.batch
    report = audit_batch(batch, dataset_metrics=False)
    test_starts = synthetic.starts(
        unit.n_test_starts, np.random.default_rng([unit.seed, 5]), skewed=False
    )
    all_demos = _episodes(batch)
    records = []
    for method in unit.methods:
        for keep in (1.0,) if method == "full" else unit.keeps:
            selected = data.select_episodes(batch, report, method, keep=keep, seed=unit.seed)
            subset = _episodes(batch.select(selected))
            kinds = [demos.kinds[i] for i in selected]
            for schedule in SCHEDULES:
                n_grad = _gradient_steps(unit, "bc_mlp", schedule, subset.n_steps, batch.n_steps)
                trained = policies.train_policy(
                    "bc_mlp",
                    subset,
                    n_gradient_steps=n_grad,
                    seed=_train_seed(unit.seed, "bc_mlp"),
                    config=policies.PolicyConfig(batch_size=POLICY_BATCH["bc_mlp"]),
                    normalization=all_demos,
                )
                success = synthetic.rollout_success(
                    lambda p, t=trained: policies.predict(t, p)[:, 0, :], test_starts
                )
                records.append(
                    {
                        "experiment": unit.experiment,
                        "dataset": "synthetic_tracking_2d",
                        "variant": "clean",
                        "seed": unit.seed,
                        "method": method,
                        "keep": keep,
                        "policy": "bc_mlp",
                        "schedule": schedule,
                        "n_selected_episodes": int(selected.size),
                        "n_selected_steps": subset.n_steps,
                        "n_pool_steps": int(batch.n_steps),
                        "n_clean_selected": kinds.count("clean"),
                        "n_duplicate_selected": kinds.count("duplicate"),
                        "n_corrupted_selected": kinds.count("corrupted"),
                        "n_gradient_steps": n_grad,
                        "compute_saved": 1.0 - n_grad / int(unit.steps["bc_mlp"]),
                        "success_rate": float(success.mean()),
                        "length_selection_corr": data.length_selection_correlation(
                            batch.lengths, selected
                        ),
                    }
                )
    return records


def run_unit(unit: Unit, *, threads: int = 1) -> list[dict]:
    """Run ``unit`` in this process (torch configured deterministic with ``threads``)."""
    policies.configure_torch(threads)
    if unit.experiment == "synthetic":
        return run_synthetic_unit(unit)
    return run_real_unit(unit)
