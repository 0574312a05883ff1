"""Length fences per task: a shorter task in a multi-task dataset is not "short"."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calibra_engine.audit import audit_batch
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from calibra_engine.formats.detect import load_dataset
from calibra_engine.formats.lerobot.write import write_lerobot_v3
from calibra_engine.metrics.task import episode_length_flags
from calibra_engine.metrics.tasks import TASK_FENCE_EPISODES, length_fences
from tests.audit.test_drivers import assert_same_per_episode
from tests.strategies import batch_from_episodes


def test_each_task_large_enough_is_fenced_by_its_own_lengths():
    lengths = np.r_[np.full(45, 100) + np.arange(45) % 7, np.full(6, 40) + np.arange(6) % 3]
    tasks = np.r_[np.zeros(45, np.int64), np.ones(6, np.int64)]
    pooled_short, pooled = episode_length_flags(lengths)
    assert pooled_short[45:].all()  # pooled: Q1 = 101, IQR 3 -> fence 96.5; all of task 1 short
    fences = length_fences(lengths, tasks)
    assert fences.pooled_steps == pooled
    assert fences.tasks.tolist() == [0, 1]
    own = fences.of(tasks, tasks.size)
    assert not (lengths < own).any()
    # a task-1 episode cut to 15 steps is short within its task (fence 40 - 1.5 * 1.5 = 37.75)
    cut = lengths.copy()
    cut[-1] = 15
    assert (cut < length_fences(cut, tasks).of(tasks, tasks.size)).tolist() == [False] * 50 + [True]


def test_a_task_too_small_for_its_own_fence_and_unknown_tasks_keep_the_pooled_fence():
    lengths = np.r_[np.full(40, 100), np.full(TASK_FENCE_EPISODES - 1, 40)]
    tasks = np.r_[np.zeros(40, np.int64), np.full(TASK_FENCE_EPISODES - 1, 7)]
    fences = length_fences(lengths, tasks)
    _, pooled = episode_length_flags(lengths)
    assert fences.tasks.tolist() == [0]
    assert np.array_equal(fences.of(tasks, tasks.size)[40:], np.full(4, pooled))
    assert np.array_equal(fences.of(np.array([3]), 1), [pooled])  # a task it has not seen
    assert length_fences(lengths).tasks.size == 0
    every_own = length_fences(lengths, np.arange(lengths.size))  # free-text task per episode
    assert every_own.tasks.size == 0


def _reach(n_steps, rng, amplitude):
    s = np.linspace(0, 1, n_steps)[:, None]
    goal = amplitude * rng.uniform(0.5, 1.5, amplitude.shape)  # each demo its own goal
    path = goal * (10 * s**3 - 15 * s**4 + 6 * s**5)  # minimum-jerk reach, rest to rest
    detour = rng.uniform(-0.3, 0.3, amplitude.shape) * np.sin(np.pi * s) ** 2
    return path + detour + rng.normal(0, 1e-3, path.shape)


def _two_tasks(n_long=40, n_short=8, seed=0):
    """Task 0: reaches of ~100 steps; task 1: another task, ~40 steps, another end state."""
    rng = np.random.default_rng(seed)
    long = [
        _reach(100 + rng.integers(-4, 5), rng, np.array([1.0, -0.5, 0.3])) for _ in range(n_long)
    ]
    short = [
        _reach(40 + rng.integers(-2, 3), rng, np.array([-0.4, 0.8, 0.1])) for _ in range(n_short)
    ]
    batch = batch_from_episodes([*long, *short], fps_hz=30.0)
    return replace(batch, task_index=np.r_[np.zeros(n_long), np.ones(n_short)].astype(np.int64))


def test_a_shorter_task_passes_in_every_driver_and_the_drivers_agree():
    batch = _two_tasks()
    report = audit_batch(batch, n_resamples=20)
    length_kinds = {"short_episode", "truncated"}
    assert not {f.kind for e in report.episodes for f in e.flags} & length_kinds
    pooled = audit_batch(replace(batch, task_index=None), n_resamples=20)
    flagged = {f.kind for e in pooled.episodes[40:] for f in e.flags}
    assert "short_episode" in flagged  # without tasks, the other task reads as cut short
    assert_same_per_episode(batch)  # in memory, streamed and watch: the same per episode


def test_a_lerobot_source_indexes_each_episodes_task(tmp_path):
    batch = _two_tasks(n_long=12, n_short=6)
    root = write_lerobot_v3(batch, tmp_path / "two_tasks", tasks=("reach", "other reach"))
    loaded = load_dataset(root)
    from calibra_engine.audit.streaming import open_source

    source = open_source(root)
    np.testing.assert_array_equal(source.episode_task_index, loaded.task_index)
    streamed = audit_streaming(
        source,
        n_resamples=20,
        max_chunk_steps=400,  # several chunks, one reference sample of every episode
        max_reference_episodes=loaded.n_episodes,
        max_reference_steps=loaded.n_steps,
    )
    np.testing.assert_array_equal(streamed.verdicts, audit_batch(loaded, n_resamples=20).verdicts)
    assert not any(f.kind == "short_episode" for e in streamed.episodes for f in e.flags)
    assert BatchSource(loaded).episode_task_index is loaded.task_index


def test_a_task_that_never_uses_a_dim_is_judged_by_its_own_episodes():
    # task 1 holds the third dim still in all its episodes (a one-arm task of a two-arm
    # robot): among its own episodes that dim never moves, so it is not "dead" there
    batch = _two_tasks(n_long=45, n_short=5)
    action = batch.action.copy()
    for start, stop in zip(batch.offsets[45:-1], batch.offsets[46:], strict=True):
        action[start:stop, 2] = action[start, 2]
    one_arm = replace(batch, action=action)
    report = audit_batch(one_arm, n_resamples=20)
    assert not any(f.kind == "dead_dimension" for e in report.episodes for f in e.flags)
    pooled = audit_batch(replace(one_arm, task_index=None), n_resamples=20)
    dead = [any(f.kind == "dead_dimension" for f in e.flags) for e in pooled.episodes]
    assert all(dead[45:]) and not any(dead[:45])  # pooled: it moves in 45 of 49 others
    # a task's own dead dim is still found: one more task-0 episode with the dim held still
    held = action.copy()
    held[batch.offsets[0] : batch.offsets[1], 2] = held[batch.offsets[0], 2]
    again = audit_batch(replace(batch, action=held), n_resamples=20)
    assert [f.kind for f in again.episodes[0].flags] == ["dead_dimension"]
    assert_same_per_episode(one_arm)


def test_a_short_episode_is_truncated_by_where_its_own_task_ends():
    batch = _two_tasks(n_long=40, n_short=8)
    rng = np.random.default_rng(5)
    episodes = [
        batch.action[s:e] for s, e in zip(batch.offsets[:-1], batch.offsets[1:], strict=True)
    ]
    fast = _reach(20, rng, np.array([-0.4, 0.8, 0.1]))  # quicker, and it gets there and rests
    episodes[-1] = np.r_[fast, fast[-1] + rng.normal(0, 1e-3, (3, 3))]
    episodes[-2] = episodes[-2][:16]  # cut off mid-reach
    cut = replace(batch_from_episodes(episodes, fps_hz=30.0), task_index=batch.task_index)
    report = audit_batch(cut, n_resamples=20)
    kinds = [{f.kind for f in e.flags} for e in report.episodes]
    assert kinds[-1] == {"short_episode"}  # short within its task, ends where its task ends
    assert "truncated" in kinds[-2]
    assert not any(k & {"short_episode", "truncated"} for k in kinds[:-2])
    pooled = audit_batch(replace(cut, task_index=None), n_resamples=20)
    assert "truncated" in {f.kind for f in pooled.episodes[-1].flags}  # task 0's end state
