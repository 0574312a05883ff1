"""What an HDF5 demonstration file declares about its environment (robosuite, robomimic, Isaac Lab).

The layout version, the control rate, the arm controller's width and the control mode
(``delta`` / ``velocity`` / ``position``), read from the ``env_args`` / ``env_info`` JSON
attributes of the top-level ``data`` group; used by :mod:`calibra_engine.formats.hdf5`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import h5py
import numpy as np

__all__ = ["FileInfo", "control_mode", "file_info"]

_CONTROLLER_DIMS = {"OSC_POSE": 6, "OSC_POSITION": 3, "IK_POSE": 6}
_ROBOT_JOINTS = {"Panda": 7, "Sawyer": 7, "IIWA": 7, "Jaco": 7, "Kinova3": 7, "UR5e": 6}


@dataclass(frozen=True)
class FileInfo:
    """What one file declares: layout version, control rate (Hz), arm width, control mode."""

    version: str
    fps_hz: float | None
    arm_dims: int | None
    control: str | None = None


def _attr_json(attrs: h5py.AttributeManager, name: str) -> dict:
    value = attrs.get(name)
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if not isinstance(value, str):
        return {}
    try:
        parsed = json.loads(value)
    except ValueError:
        return {}
    return parsed if isinstance(parsed, dict) else {}


def file_info(data: h5py.Group, demo_names: list[str]) -> FileInfo:
    """The layout (Isaac Lab, robomimic, robosuite 0.3 or 1.x) and what its JSON declares."""
    env_args, env_info = _attr_json(data.attrs, "env_args"), _attr_json(data.attrs, "env_info")
    demos = [data[name] for name in demo_names]
    if any(isinstance(demo.get("initial_state"), h5py.Group) for demo in demos):
        version, config = "isaaclab", env_args.get("env_kwargs", {})  # no control_freq stored
    elif env_args or any("obs" in demo for demo in demos):
        version, config = "robomimic", env_args.get("env_kwargs", {})
    elif not any("actions" in demo for demo in demos):
        version, config = "robosuite-0.3", env_info
    else:
        repository = data.attrs.get("repository_version", "1.x")
        if isinstance(repository, bytes):
            repository = repository.decode("utf-8", errors="replace")
        version, config = f"robosuite-{repository}", env_info
    freq = config.get("control_freq", data.attrs.get("control_freq"))
    fps_hz = float(freq) if isinstance(freq, int | float | np.number) and freq > 0 else None
    control = "velocity" if version == "robosuite-0.3" else control_mode(config)
    return FileInfo(version=version, fps_hz=fps_hz, arm_dims=_arm_dims(config), control=control)


def control_mode(config: dict) -> str | None:
    """``delta``/``velocity``/``position`` from robosuite/robomimic ``controller_configs``.

    OSC and IK controllers take per-step deltas unless ``control_delta`` is false;
    ``JOINT_VELOCITY`` takes velocities; ``JOINT_POSITION`` takes deltas by default in
    robosuite (``control_delta`` absent or true) — the ``input_max``/``input_min`` scaling
    applies to an offset from the current pose. None when no controller is declared.
    """
    controller = config.get("controller_configs")
    if not isinstance(controller, dict):
        return None
    parts = controller.get("body_parts")  # robosuite >= 1.5 composite controllers
    if isinstance(parts, dict) and parts:
        controller = next(iter(parts.values()))
        if not isinstance(controller, dict):
            return None
    kind = str(controller.get("type", "")).upper()
    if kind == "JOINT_VELOCITY":
        return "velocity"
    if kind.startswith(("OSC", "IK", "JOINT_POSITION")):
        return "delta" if controller.get("control_delta", True) else "position"
    return None


def _arm_dims(config: dict) -> int | None:
    controller = config.get("controller_configs")
    if not isinstance(controller, dict):
        return None
    parts = controller.get("body_parts")  # robosuite >= 1.5 composite controllers
    if isinstance(parts, dict) and len(parts) == 1:
        controller = next(iter(parts.values()))
    robots = config.get("robots")
    robots = [robots] if isinstance(robots, str) else robots
    single = isinstance(robots, list) and len(robots) == 1
    kind = str(controller.get("type", ""))
    if kind in _CONTROLLER_DIMS:
        return _CONTROLLER_DIMS[kind]
    if kind.startswith("JOINT_") and single:
        return _ROBOT_JOINTS.get(str(robots[0]))
    return None
