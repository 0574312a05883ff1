"""Controlled synthetic task: 2-D closed-loop trajectory tracking with clean, duplicated and corrupted demos.

A point robot at position ``p`` (m) is driven by a velocity command ``a`` (m/s) at 20 Hz
(``p[t+1] = p[t] + dt · a[t]``). The expert is a time-invariant swirling vector field into the
goal at the origin whose swirl depends on both radius and angle, so a policy must have seen
the part of the plane it is started in. Demonstration starts are skewed (70 % within about
±30° of angle 0), test starts are uniform in angle, so coverage matters.

Dataset of one seed (100 demonstrations, order shuffled):

* 60 clean expert demos (action noise 0.01 m/s);
* 20 near-duplicates: 4 clean demos × 5 copies with 1e-3 noise (originals placed first);
* 20 corrupted demos: 3–5 one-step jerk spikes (1.5 m/s) plus 1–2 velocity discontinuities
  (6 steps with the command rotated by 90°), executed in the simulator so the recorded state
  follows the glitch.

Success of a rollout: it ends within ``GOAL_TOLERANCE_M`` of the goal within ``MAX_STEPS``
steps AND never leaves a tube of ``TUBE_M`` around the expert's own path from the same start
(a tracking task, not only reaching).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths

DT_S = 0.05
MAX_SPEED_M_PER_S = 0.6
GOAL_TOLERANCE_M = 0.05
TUBE_M = 0.08
MAX_STEPS = 200
DEMO_STOP_M = 0.02
N_CLEAN, N_DUPLICATE, N_CORRUPTED = 60, 20, 20


def expert_velocity(position: NDArray[np.float64]) -> NDArray[np.float64]:
    """Expert command (m/s) at positions of shape (n, 2): speed · rotate(β) · (−p / r)."""
    r = np.linalg.norm(position, axis=1)
    theta = np.arctan2(position[:, 1], position[:, 0])
    beta = 0.6 * r * (1.0 + 0.6 * np.sin(2.0 * theta))  # swirl (rad), grows with radius
    speed = MAX_SPEED_M_PER_S * np.tanh(3.0 * r)
    inward = -position / np.maximum(r, 1e-9)[:, None]
    cos_b, sin_b = np.cos(beta), np.sin(beta)
    rotated = np.stack(
        [cos_b * inward[:, 0] - sin_b * inward[:, 1], sin_b * inward[:, 0] + cos_b * inward[:, 1]],
        1,
    )
    return speed[:, None] * rotated


def starts(n: int, rng: np.random.Generator, *, skewed: bool) -> NDArray[np.float64]:
    """Start positions of shape (n, 2): radius 0.7–1.3 m; angle skewed (demos) or uniform."""
    radius = rng.uniform(0.7, 1.3, n)
    angle = rng.uniform(-np.pi, np.pi, n)
    if skewed:
        dense = rng.random(n) < 0.7
        angle[dense] = rng.vonmises(0.0, 4.0, int(dense.sum()))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1)


def _demo(start: NDArray, rng: np.random.Generator, *, corrupt: bool) -> tuple[NDArray, NDArray]:
    """One demonstration: states (n, 2) and recorded actions (n, 2)."""
    glitch = {}
    if corrupt:
        for step in rng.choice(np.arange(3, 40), size=int(rng.integers(3, 6)), replace=False):
            direction = rng.normal(size=2)
            glitch[int(step)] = 1.5 * direction / np.linalg.norm(direction)
        for start_step in rng.choice(np.arange(5, 35), size=int(rng.integers(1, 3)), replace=False):
            for step in range(int(start_step), int(start_step) + 6):
                glitch.setdefault(step, "rotate")
    states, actions = [], []
    position = start.copy()
    for step in range(MAX_STEPS):
        command = expert_velocity(position[None])[0] + rng.normal(0.0, 0.01, 2)
        extra = glitch.get(step)
        if isinstance(extra, str):
            command = np.array([-command[1], command[0]])
        elif extra is not None:
            command = command + extra
        states.append(position.copy())
        actions.append(command)
        position = position + DT_S * command
        if np.linalg.norm(position) < DEMO_STOP_M:
            break
    return np.asarray(states), np.asarray(actions)


@dataclass(frozen=True)
class SyntheticDemos:
    """One seed's 100 demonstrations and which kind each is (``clean``/``duplicate``/``corrupted``)."""

    batch: EpisodeBatch
    kinds: tuple[str, ...]


def make_demos(seed: int) -> SyntheticDemos:
    """Generate the 100-demo dataset of ``seed`` (see module docstring)."""
    rng = np.random.default_rng([seed, 2024])
    clean_starts = starts(N_CLEAN, rng, skewed=True)
    clean = [_demo(s, rng, corrupt=False) for s in clean_starts]
    dense = np.flatnonzero(np.abs(np.arctan2(clean_starts[:, 1], clean_starts[:, 0])) < 0.5)
    originals = rng.choice(dense, 4, replace=False)
    copies = []
    for original in originals:
        for _ in range(N_DUPLICATE // 4):
            state, action = clean[int(original)]
            noisy_state = state + rng.normal(0.0, 1e-3, state.shape)
            copies.append((noisy_state, action + rng.normal(0.0, 1e-3, action.shape)))
    corrupted = [_demo(s, rng, corrupt=True) for s in starts(N_CORRUPTED, rng, skewed=True)]
    demos = clean + copies + corrupted
    kinds = ["clean"] * N_CLEAN + ["duplicate"] * N_DUPLICATE + ["corrupted"] * N_CORRUPTED
    order = rng.permutation(len(demos))
    # put each duplicated original before its copies, so the copies are the flagged ones
    for group, original in enumerate(originals):
        members = [int(original), *range(N_CLEAN + 5 * group, N_CLEAN + 5 * group + 5)]
        slots = sorted(int(np.flatnonzero(order == m)[0]) for m in members)
        for slot, member in zip(slots, members, strict=True):
            order[slot] = member
    demos = [demos[i] for i in order]
    lengths = [d[0].shape[0] for d in demos]
    batch = EpisodeBatch(
        action=np.concatenate([d[1] for d in demos]).astype(np.float32),
        state=np.concatenate([d[0] for d in demos]).astype(np.float32),
        timestamp_s=np.concatenate([np.arange(n) * DT_S for n in lengths]),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(demos), dtype=np.int64),
        fps_hz=1.0 / DT_S,
        action_names=("vx", "vy"),
        state_names=("x", "y"),
    )
    return SyntheticDemos(batch, tuple(kinds[i] for i in order))


def _expert_paths(test_starts: NDArray) -> NDArray[np.float64]:
    """Noise-free expert paths from every start, shape (n, MAX_STEPS + 1, 2)."""
    paths = np.empty((test_starts.shape[0], MAX_STEPS + 1, 2))
    paths[:, 0] = test_starts
    for step in range(MAX_STEPS):
        paths[:, step + 1] = paths[:, step] + DT_S * expert_velocity(paths[:, step])
    return paths


def rollout_success(policy_fn, test_starts: NDArray) -> NDArray[np.bool_]:
    """Closed-loop success per start (all starts simulated at once, one step per loop turn).

    ``policy_fn`` maps positions (n, 2) float32 to commands (n, 2) in m/s; commands are
    clipped to twice the expert's top speed (actuator limit).
    """
    reference = _expert_paths(test_starts)
    position = test_starts.astype(np.float64).copy()
    reached = np.zeros(position.shape[0], dtype=bool)
    max_deviation_m = np.zeros(position.shape[0])
    for _ in range(MAX_STEPS):
        command = np.asarray(policy_fn(position.astype(np.float32)), dtype=np.float64)
        speed = np.linalg.norm(command, axis=1, keepdims=True)
        command = command * np.minimum(1.0, 2 * MAX_SPEED_M_PER_S / np.maximum(speed, 1e-9))
        position = np.where(reached[:, None], position, position + DT_S * command)
        gap = np.linalg.norm(reference - position[:, None, :], axis=2).min(axis=1)
        max_deviation_m = np.maximum(max_deviation_m, np.where(reached, 0.0, gap))
        reached |= np.linalg.norm(position, axis=1) < GOAL_TOLERANCE_M
    return reached & (max_deviation_m <= TUBE_M)
