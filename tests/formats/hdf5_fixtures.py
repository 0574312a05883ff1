"""Writers for small robomimic / robosuite HDF5 files, returning what they wrote.

Each writer takes a target path (usually under ``tmp_path``), writes a file with the
layout its name says, and returns ``{"demo_N": {dataset_name: array}}`` holding the exact
float64 arrays written, so tests can compare the loaded batch against them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import h5py
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PROPRIOCEPTION_KEYS",
    "write_robomimic_hdf5",
    "write_robosuite03_hdf5",
    "write_robosuite1_hdf5",
]

Written = dict[str, dict[str, NDArray[np.float64]]]

# robomimic low-dim observation keys and their widths (robomimic Lift, Panda)
PROPRIOCEPTION_KEYS = {
    "robot0_eef_pos": 3,
    "robot0_eef_quat": 4,
    "robot0_gripper_qpos": 2,
    "robot0_joint_pos": 7,
}


def _smooth(rng: np.random.Generator, n_steps: int, n_dims: int) -> NDArray[np.float64]:
    t = np.linspace(0.0, 1.0, n_steps)[:, None]
    phase = rng.uniform(0, 2 * np.pi, n_dims)
    return np.sin(2 * np.pi * t + phase) * rng.uniform(0.1, 1.0, n_dims)


def write_robomimic_hdf5(
    path: Path,
    *,
    demo_lengths: Mapping[int, int] | None = None,
    action_dim: int = 7,
    control_freq_hz: float | None = 10.0,
    controller: str = "OSC_POSE",
    with_images: bool = True,
    seed: int = 0,
) -> Written:
    """A robomimic file: ``data/demo_N/{actions, obs/*}``, ``env_args`` JSON, ``num_samples``.

    ``demo_lengths`` maps demo number N to its step count (default ``{1: 30, 2: 25, 10: 40}``,
    written in the order 10, 2, 1 so the file's own order is not numeric). Observations hold the
    ``PROPRIOCEPTION_KEYS`` plus ``object`` (10 values, not proprioception) and, with
    ``with_images``, ``agentview_image`` (n, 8, 8, 3) uint8.
    """
    demo_lengths = {1: 30, 2: 25, 10: 40} if demo_lengths is None else demo_lengths
    rng = np.random.default_rng(seed)
    env_kwargs: dict = {"robots": ["Panda"], "controller_configs": {"type": controller}}
    if control_freq_hz is not None:
        env_kwargs["control_freq"] = control_freq_hz
    written: Written = {}
    with h5py.File(path, "w") as h5:
        data = h5.create_group("data")
        data.attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "type": 1, "env_kwargs": env_kwargs}
        )
        data.attrs["total"] = int(sum(demo_lengths.values()))
        for number in sorted(demo_lengths, reverse=True):
            n_steps = demo_lengths[number]
            name = f"demo_{number}"
            group = data.create_group(name)
            group.attrs["num_samples"] = n_steps
            arrays = {"actions": _smooth(rng, n_steps, action_dim)}
            arrays["actions"][:, -1] = np.where(np.arange(n_steps) < n_steps // 2, -1.0, 1.0)
            group.create_dataset("actions", data=arrays["actions"])
            for key, width in {**PROPRIOCEPTION_KEYS, "object": 10}.items():
                arrays[key] = _smooth(rng, n_steps, width)
                group.create_dataset(f"obs/{key}", data=arrays[key])
            if with_images:
                image = rng.integers(0, 255, (n_steps, 8, 8, 3), dtype=np.uint8)
                group.create_dataset("obs/agentview_image", data=image)
            group.create_dataset("rewards", data=np.zeros(n_steps))
            written[name] = arrays
    return written


def write_robosuite03_hdf5(
    path: Path,
    *,
    demo_lengths: Mapping[int, int] | None = None,
    states_only: Sequence[int] = (),
    n_joints: int = 7,
    seed: int = 0,
) -> Written:
    """A robosuite 0.3 file: ``data/demo_N/{states, joint_velocities, gripper_actuations}``.

    Demos listed in ``states_only`` get ``states`` alone (as some 0.3 recordings do). Attributes
    follow robosuite 0.3 (``env``, ``date``, ``time``, ``repository_version``; ``model_file``
    per demo); no control frequency is declared.
    """
    demo_lengths = {1: 20, 2: 15, 3: 12} if demo_lengths is None else demo_lengths
    rng = np.random.default_rng(seed)
    written: Written = {}
    with h5py.File(path, "w") as h5:
        data = h5.create_group("data")
        data.attrs.update(
            {
                "env": "SawyerLift",
                "date": "1-1-2019",
                "time": "12:0:0",
                "repository_version": "0.3.0",
            }
        )
        for number, n_steps in demo_lengths.items():
            name = f"demo_{number}"
            group = data.create_group(name)
            group.attrs["model_file"] = f"model_{number}.xml"
            arrays = {"states": _smooth(rng, n_steps, 2 * n_joints + 1)}
            if number not in states_only:
                arrays["joint_velocities"] = _smooth(rng, n_steps, n_joints)
                arrays["gripper_actuations"] = np.sign(_smooth(rng, n_steps, 1))
            for key, values in arrays.items():
                group.create_dataset(key, data=values)
            written[name] = arrays
    return written


def write_robosuite1_hdf5(
    path: Path,
    *,
    demo_lengths: Mapping[int, int] | None = None,
    action_dim: int = 7,
    seed: int = 0,
) -> Written:
    """A robosuite 1.x file like the shipped ``demo.hdf5``: ``demo_N/{states, actions}``."""
    demo_lengths = {1: 16, 2: 9} if demo_lengths is None else demo_lengths
    rng = np.random.default_rng(seed)
    env_info = {"env_name": "Lift", "robots": "Panda", "controller_configs": {"type": "OSC_POSE"}}
    written: Written = {}
    with h5py.File(path, "w") as h5:
        data = h5.create_group("data")
        data.attrs.update(
            {"env": "Lift", "env_info": json.dumps(env_info), "repository_version": "1.0.0"}
        )
        for number, n_steps in demo_lengths.items():
            name = f"demo_{number}"
            arrays = {
                "states": _smooth(rng, n_steps, 10),
                "actions": _smooth(rng, n_steps, action_dim),
            }
            for key, values in arrays.items():
                data.create_dataset(f"{name}/{key}", data=values)
            data[name].attrs["model_file"] = f"model_{number}.xml"
            written[name] = arrays
    return written
