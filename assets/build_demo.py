"""Build the embedded demo dataset: a small LeRobot v3.0 dataset with known, documented faults.

Run ``python assets/build_demo.py`` to regenerate ``assets/demo/`` and
``assets/demo_faults.json`` (the ground truth the tests check ``calibra audit`` against).
The output is deterministic (seeded).

Contents: 60 episodes of a simulated 6-joint arm with a gripper at 30 Hz, three behaviours
(reach-left, reach-right, lift), 4–8 s each, built from minimum-jerk sub-movements with
small operator tremor. Eleven episodes carry one injected fault each (see FAULTS). One camera,
``observation.images.front``, shows the arm drawn from its actions (``assets/demo_camera.py``;
rebuilding it needs PyAV, ``pip install av``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from calibra_engine.batch import DatasetSource, EpisodeBatch, offsets_from_lengths  # noqa: E402
from calibra_engine.faultinject import DETECTED_BY, inject  # noqa: E402
from calibra_engine.formats.lerobot.write import write_lerobot_v3  # noqa: E402

sys.path.insert(0, str(ROOT))
from demo_camera import add_camera  # noqa: E402

FPS_HZ = 30.0
N_EPISODES = 60
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "wrist_yaw")
NAMES = (*(f"{j}.pos" for j in JOINTS), "gripper.pos")
TASKS = ("reach left and grasp", "reach right and grasp", "lift the block")
# episode index -> injected fault (the kinds of calibra_engine.faultinject, plus idle_start)
FAULTS = {
    7: "jerk_spikes",
    13: "dropped_frames",
    19: "timestamp_jitter",
    25: "frozen_block",
    31: "zeroed_block",
    37: "near_duplicate",
    41: "exact_duplicate",
    46: "truncation",
    50: "nan_values",
    54: "dead_dimension",
    58: "idle_start",
}
TWINS = {37: 3, 41: 10}
EXPECTED_FLAG = {kind: flags[0] for kind, flags in DETECTED_BY.items()} | {"idle_start": "idle"}


def minimum_jerk(n_steps: int) -> np.ndarray:
    """Minimum-jerk profile 10τ³ − 15τ⁴ + 6τ⁵ sampled at n_steps points of [0, 1]."""
    tau = np.linspace(0.0, 1.0, n_steps)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def episode(behaviour: int, rng: np.random.Generator) -> np.ndarray:
    """One smooth demonstration: home → target (close gripper) → place → home, (n_steps, 7)."""
    home = np.array([0.0, -0.6, 1.2, 0.3, 0.0, 0.0])
    targets = {
        0: np.array([0.8, 0.2, 0.6, -0.2, 0.4, 0.1]),
        1: np.array([-0.8, 0.2, 0.6, -0.2, -0.4, -0.1]),
        2: np.array([0.0, 0.5, 0.2, 0.6, 0.0, 0.5]),
    }
    target = targets[behaviour] + rng.normal(0, 0.08, 6)
    place = target + np.array([0.0, -0.4, 0.3, 0.1, 0.0, 0.0]) + rng.normal(0, 0.05, 6)
    waypoints = [home, target, place, home + rng.normal(0, 0.02, 6)]
    durations = rng.integers(35, 65, size=3)
    segments = [
        a + (b - a) * minimum_jerk(int(n))[:, None]
        for a, b, n in zip(waypoints[:-1], waypoints[1:], durations, strict=True)
    ]
    joints = np.concatenate(segments)
    n = joints.shape[0]
    tremor = np.cumsum(rng.normal(0, 0.0015, size=(n, 6)), axis=0)
    kernel = np.ones(9) / 9  # low-pass the tremor: operators do not shake at 30 Hz
    tremor = np.stack([np.convolve(tremor[:, d], kernel, mode="same") for d in range(6)], 1)
    grasp = np.zeros(n)
    closed = slice(int(durations[0]), int(durations[0] + durations[1]))
    grasp[closed] = 1.0
    grasp = np.convolve(grasp, np.ones(7) / 7, mode="same")
    return np.column_stack([joints + tremor, 0.1 + 0.8 * grasp]).astype(np.float32)


def build(out_dir: Path = ROOT / "demo") -> dict:
    """Generate the dataset at ``out_dir`` and return the fault manifest."""
    rng = np.random.default_rng(20261213)
    behaviours = np.arange(N_EPISODES) % 3
    actions = [episode(int(b), rng) for b in behaviours]
    times = [np.arange(a.shape[0]) / FPS_HZ for a in actions]
    scale = np.ptp(np.concatenate(actions), axis=0).astype(np.float64)
    manifest = {}
    for index, kind in FAULTS.items():
        if kind == "idle_start":
            idle = np.repeat(actions[index][:1], int(3.0 * FPS_HZ), axis=0)
            actions[index] = np.concatenate([idle, actions[index]])
            times[index] = np.arange(actions[index].shape[0]) / FPS_HZ
            steps = (0, idle.shape[0])
        else:
            twin = actions[TWINS[index]] if index in TWINS else None
            result = inject(kind, actions[index], times[index], scale=scale, rng=index, twin=twin)
            actions[index], times[index], steps = result.action, result.timestamp_s, result.steps
        manifest[str(index)] = {
            "fault": kind,
            "expected_flag": EXPECTED_FLAG[kind],
            "steps": list(steps),
            **({"twin_of": TWINS[index]} if index in TWINS else {}),
        }
    # the state lags the commanded action by two steps, as a position-controlled arm does
    states = [np.concatenate([a[:1], a[:1], a[:-2]])[:, :6] for a in actions]
    batch = EpisodeBatch(
        action=np.concatenate(actions),
        state=np.concatenate(states),
        timestamp_s=np.concatenate(times),
        offsets=offsets_from_lengths([a.shape[0] for a in actions]),
        episode_index=np.arange(N_EPISODES),
        task_index=behaviours,
        fps_hz=FPS_HZ,
        action_names=NAMES,
        state_names=NAMES[:6],
        source=DatasetSource("synthetic", "assets/build_demo.py"),
    )
    write_lerobot_v3(batch, out_dir, tasks=TASKS, robot_type="calibra_demo_arm", overwrite=True)
    add_camera(out_dir, actions, times)
    document = {
        "dataset": "assets/demo",
        "generator": "assets/build_demo.py",
        "n_episodes": N_EPISODES,
        "n_steps": batch.n_steps,
        "faults": manifest,
    }
    (ROOT / "demo_faults.json").write_text(json.dumps(document, indent=2) + "\n")
    return document


if __name__ == "__main__":
    doc = build()
    print(f"wrote assets/demo: {doc['n_episodes']} episodes, {doc['n_steps']} steps")
