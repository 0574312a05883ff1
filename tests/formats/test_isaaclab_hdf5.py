"""Isaac Lab / Isaac Lab Mimic HDF5 demos (issue #14 item 5), written the way Isaac Lab's
``HDF5DatasetFileHandler`` writes them: ``data`` with ``env_args`` = {"env_name", "type": 2},
``demo_N`` groups with ``num_samples``/``success`` attributes, ``actions``,
``processed_actions``, ``obs/<term>`` (proprioception, camera images, Mimic's
``obs/datagen_info`` 4x4 poses and subtask signals), ``states/articulation/<asset>/...`` and
``initial_state/...`` groups."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from calibra_engine.formats import load_dataset

REPO = Path(__file__).resolve().parents[2]
PROPRIOCEPTION = {"joint_pos": 9, "joint_vel": 9, "eef_pos": 3, "eef_quat": 4, "gripper_pos": 2}


def write_isaaclab(path: Path, lengths: list[int], *, seed: int = 0) -> Path:
    """An Isaac Lab Mimic-style file; demo ``i`` has ``lengths[i]`` steps of 7-D IK-rel actions."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = int(sum(lengths))
        data.attrs["env_args"] = json.dumps(
            {"env_name": "Isaac-Stack-Cube-Franka-IK-Rel-v0", "type": 2}
        )
        for i, n in enumerate(lengths):
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = n
            demo.attrs["success"] = True
            t = np.linspace(0, 1, n)[:, None]
            demo["actions"] = (np.sin(2 * np.pi * t * np.arange(1, 8)) * 0.1).astype(np.float32)
            demo["processed_actions"] = rng.normal(size=(n, 9)).astype(np.float32)
            obs = demo.create_group("obs")
            for key, width in PROPRIOCEPTION.items():
                obs[key] = (np.cumsum(rng.normal(size=(n, width)), axis=0) * 1e-2).astype(
                    np.float32
                )
            obs["actions"] = demo["actions"][()]
            obs["table_cam"] = np.zeros((n, 8, 8, 3), np.uint8)
            info = obs.create_group("datagen_info")
            info.create_group("object_pose")["cube_1"] = np.tile(np.eye(4), (n, 1, 1))
            info.create_group("eef_pose")["franka"] = np.tile(np.eye(4), (n, 1, 1))
            info.create_group("subtask_term_signals")["grasp_1"] = np.arange(n) > n // 2
            robot = demo.create_group("states/articulation/robot")
            robot["joint_position"] = rng.normal(size=(n, 9))
            robot["joint_velocity"] = rng.normal(size=(n, 9))
            demo.create_group("initial_state/articulation/robot")["joint_position"] = np.zeros(
                (1, 9)
            )
    return path


def test_isaaclab_demos_load_with_proprioceptive_state(tmp_path):
    path = write_isaaclab(tmp_path / "stack.hdf5", [50, 60, 45])
    batch = load_dataset(path)
    assert batch.source.version == "isaaclab"
    assert batch.n_episodes == 3 and batch.lengths.tolist() == [50, 60, 45]
    assert batch.episode_index.tolist() == [0, 1, 2]
    assert batch.action.shape == (155, 7)
    with h5py.File(path) as f:
        np.testing.assert_array_equal(batch.action[:50], f["data/demo_0/actions"][()])
    # obs keys in sorted order: eef_pos, eef_quat, gripper_pos, joint_pos, joint_vel
    assert batch.state.shape == (155, sum(PROPRIOCEPTION.values()))
    assert batch.state_names[0] == "eef_pos_0"
    assert batch.fps_hz == 20.0 and batch.timestamps_synthesized
    assert any("no control frequency declared" in w for w in batch.warnings)


def test_state_key_can_pick_an_isaaclab_obs_term(tmp_path):
    path = write_isaaclab(tmp_path / "stack.hdf5", [30, 30])
    batch = load_dataset(path, state_key="joint_pos")
    assert batch.state.shape == (60, 9)


def test_cli_audits_an_isaaclab_file(tmp_path):
    path = write_isaaclab(tmp_path / "stack.hdf5", [80] * 6)
    result = subprocess.run(
        [sys.executable, "-m", "calibra_engine.cli", "audit", str(path), "--json"],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["dataset"]["episodes"] == 6
    assert report["dataset"]["version"] == "isaaclab"


def test_robomimic_files_keep_their_label(tmp_path):
    from tests.formats.hdf5_fixtures import write_robomimic_hdf5

    write_robomimic_hdf5(tmp_path / "lift.hdf5")
    assert load_dataset(tmp_path / "lift.hdf5").source.version == "robomimic"
