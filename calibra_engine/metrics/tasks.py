"""Tasks as references of their own: which tasks, their length fences, end states, dim motion.

A dataset of several tasks (LeRobot's ``task_index``: LIBERO's suites, a repository that
records a second task beside the first) mixes populations: a shorter task, a task that ends
elsewhere, a one-arm task of a two-arm robot. Judged against the pooled dataset, every
episode of a task that is a minority looks short, truncated or dead-dimensioned. A task with
at least ``TASK_FENCE_EPISODES`` episodes (where a Tukey fence's Q1 is not its shortest
episode alone, as for a whole dataset: docs/detection.md, "Tiny datasets") is therefore its
own reference for the episode-length fence, the final-state reference of truncation and the
dead-dimension counts; a smaller task, or a dataset whose every episode names its own task
(free-text instructions), keeps the pooled reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics.task import (
    STABLE_REFERENCE_EPISODES,
    episode_length_flags,
    final_references,
    tukey_upper_fence,
)

__all__ = [
    "TASK_FENCE_EPISODES",
    "LengthFences",
    "TaskFinals",
    "TaskMotion",
    "length_fences",
    "own_tasks",
    "per_episode",
    "task_finals",
    "task_motion",
    "task_rows",
]

# a task is a reference of its own from the count where a whole dataset's fence is stable
TASK_FENCE_EPISODES = STABLE_REFERENCE_EPISODES


@dataclass(frozen=True)
class LengthFences:
    """Lower length fences: one over every episode, and one per task large enough for its own.

    Attributes
    ----------
    pooled_steps : float
        :func:`episode_length_flags`' fence over every episode.
    tasks : ndarray of shape (k,), int64
        Tasks (``task_index``) with at least ``TASK_FENCE_EPISODES`` episodes, ascending.
    task_steps : ndarray of shape (k,), float64
        The fence over each of those tasks' episodes.
    """

    pooled_steps: float
    tasks: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    task_steps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def of(self, task_index: NDArray[np.integer] | None, n_episodes: int) -> NDArray[np.float64]:
        """The fence each of ``n_episodes`` episodes of tasks ``task_index`` is judged by."""
        return per_episode(self.pooled_steps, self.task_steps, self.tasks, task_index, n_episodes)


def own_tasks(task_index: NDArray[np.integer] | None) -> NDArray[np.int64]:
    """Tasks that are a reference population of their own: at least ``TASK_FENCE_EPISODES``
    episodes, in a dataset of more than one task (ascending; empty otherwise)."""
    if task_index is None:
        return np.zeros(0, np.int64)
    tasks, counts = np.unique(np.asarray(task_index, dtype=np.int64), return_counts=True)
    if tasks.size <= 1:
        return np.zeros(0, np.int64)
    return tasks[counts >= TASK_FENCE_EPISODES]


def task_rows(
    tasks: NDArray[np.int64], task_index: NDArray[np.integer] | None, n_episodes: int
) -> NDArray[np.int64]:
    """Row of each episode's task in ``tasks`` (sorted), -1 where it has none; (n_episodes,)."""
    out = np.full(n_episodes, -1, np.int64)
    if task_index is None or not tasks.size:
        return out
    task_index = np.asarray(task_index, dtype=np.int64)
    at = np.minimum(np.searchsorted(tasks, task_index), tasks.size - 1)
    own = tasks[at] == task_index
    out[own] = at[own]
    return out


def length_fences(
    lengths: NDArray[np.integer], task_index: NDArray[np.integer] | None = None
) -> LengthFences:
    """:class:`LengthFences` of episodes with ``lengths`` and (optionally) ``task_index``.

    A dataset of several tasks (LeRobot's ``task_index``) holds tasks of different lengths:
    a task that is a tenth of the episodes and half as long as the rest would fall below
    the pooled fence in every episode. Each task with at least ``TASK_FENCE_EPISODES``
    episodes (where a fence's Q1 is not set by its shortest episode alone) is fenced by its
    own lengths; a smaller task, or a dataset where every episode names its own task (free
    instructions), keeps the pooled fence.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    _, pooled = episode_length_flags(lengths) if lengths.size else (None, -np.inf)
    tasks = own_tasks(task_index)
    if not tasks.size:
        return LengthFences(float(pooled))
    task_index = np.asarray(task_index, dtype=np.int64)
    fences = np.array([episode_length_flags(lengths[task_index == t])[1] for t in tasks])
    return LengthFences(float(pooled), tasks, fences)


def per_episode(
    pooled: NDArray, table: NDArray, tasks: NDArray[np.int64], task_index, n_episodes: int
) -> NDArray:
    """(n_episodes, ...): each episode's row of ``table`` (k, ...) for its task in ``tasks``,
    ``pooled`` (...) where its task has no row of its own."""
    pooled = np.asarray(pooled)
    out = np.broadcast_to(pooled, (n_episodes, *pooled.shape)).copy()
    row = task_rows(tasks, task_index, n_episodes)
    out[row >= 0] = table[row[row >= 0]]
    return out


@dataclass(frozen=True)
class TaskFinals:
    """Truncation's final-state reference and distance fence per task of its own.

    Attributes
    ----------
    tasks : ndarray of shape (k,), int64
    reference_final : ndarray of shape (k, d)
        Per task, the per-dim median of its episodes' last steps.
    distance_threshold : ndarray of shape (k,)
        Per task, Q3 + 1.5·IQR of its episodes' final distances to that reference.
    speed_threshold : ndarray of shape (k,)
        Per task, Q3 + 1.5·IQR of its episodes' final speeds ("ends moving": a task done
        faster than the rest ends faster in the dataset's typical steps).
    """

    tasks: NDArray[np.int64]
    reference_final: NDArray[np.float64]
    distance_threshold: NDArray[np.float64]
    speed_threshold: NDArray[np.float64]


def task_finals(
    last: NDArray[np.float64],
    final_speed: NDArray[np.float64],
    range_scale: NDArray[np.float64],
    task_index,
) -> TaskFinals | None:
    """:class:`TaskFinals` from every episode's last step ``last`` (n, d) and final speed (n,);
    None without tasks of their own."""
    tasks = own_tasks(task_index)
    if not tasks.size:
        return None
    task_index = np.asarray(task_index, dtype=np.int64)
    finals = [final_references(last[task_index == t], range_scale) for t in tasks]
    return TaskFinals(
        tasks,
        np.array([reference for reference, _ in finals]),
        np.array([threshold for _, threshold in finals]),
        np.array([tukey_upper_fence(final_speed[task_index == t]) for t in tasks]),
    )


@dataclass(frozen=True)
class TaskMotion:
    """Dead-dimension counts of each task of its own.

    A task that never uses a dim (a one-arm task in a bimanual dataset) is judged by its own
    episodes: there the dim does not move in the others either.

    Attributes
    ----------
    tasks : ndarray of shape (k,), int64
    n_moving, n_eligible : ndarray of shape (k, d), int64
        Per task, the episodes where each action dim moves, and where it moves or is
        measurably constant (the pooled ``AuditReference.n_moving`` / ``n_eligible``).
    """

    tasks: NDArray[np.int64]
    n_moving: NDArray[np.int64]
    n_eligible: NDArray[np.int64]


def task_motion(
    task_index, moves: NDArray[np.bool_], eligible: NDArray[np.bool_]
) -> TaskMotion | None:
    """:class:`TaskMotion` from per-episode (n, d) ``moves`` and ``eligible``; None without tasks."""
    tasks = own_tasks(task_index)
    if not tasks.size:
        return None
    row = task_rows(tasks, task_index, moves.shape[0])
    n_moving = np.zeros((tasks.size, moves.shape[1]), np.int64)
    n_eligible = np.zeros((tasks.size, moves.shape[1]), np.int64)
    own = row >= 0
    np.add.at(n_moving, row[own], moves[own])
    np.add.at(n_eligible, row[own], eligible[own])
    return TaskMotion(tasks, n_moving, n_eligible)
