"""Writers for MCAP test recordings (JSON channels and ROS 2 CDR JointState) and trajectories.

Typical use in a metric test::

    positions, timestamps_s = joint_trajectory(n_steps=400, rate_hz=50.0, spike_step=200)
    write_json_mcap(tmp_path / "ep.mcap", positions, timestamps_s)
    batch = load_mcap(tmp_path / "ep.mcap")

Timestamps are seconds from the recording start; writers convert them to integer ns
(``START_NS + round(t * 1e9)``) for ``log_time`` and, where asked, ``header.stamp``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from numpy.typing import NDArray

__all__ = [
    "JOINT_NAMES",
    "JOINT_STATE_MSGDEF",
    "START_NS",
    "TWIST_MSGDEF",
    "joint_trajectory",
    "truncate_file",
    "write_jointstate_mcap",
    "write_json_mcap",
    "write_twist_mcap",
    "write_unusable_mcap",
]

START_NS = 1_748_330_986_540_016_128  # an arbitrary wall-clock start (2025-05-27)
JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))

# ROS 2 message definitions (dependencies after '=' separator lines, as ros2 bag writes them)
_SEP = "=" * 80
JOINT_STATE_MSGDEF = f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{_SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
TWIST_MSGDEF = f"""geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
{_SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""

_VECTOR_SCHEMA = {
    "type": "object",
    "properties": {"data": {"type": "array", "items": {"type": "number"}}},
}
_JOINT_STATE_SCHEMA = {
    "type": "object",
    "properties": {
        "header": {"type": "object"},
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": {"type": "number"}},
    },
}


def joint_trajectory(
    n_steps: int = 400,
    *,
    rate_hz: float = 50.0,
    n_joints: int = 7,
    jitter_s: float = 0.0,
    spike_step: int | None = None,
    spike_rad: float = 0.2,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A smooth 7-joint sinusoidal trajectory and its clock.

    Joint ``j`` follows ``0.5 sin(2π f_j t + φ_j)`` with ``f_j`` in [0.2, 0.5] Hz.

    Parameters
    ----------
    n_steps : int, default=400
    rate_hz : float, default=50.0
        Nominal rate: step ``i`` is at ``i / rate_hz`` seconds.
    jitter_s : float, default=0.0
        Std of Gaussian timing noise added to every step but the first (kept increasing).
    spike_step : int, optional
        Step at which every joint jumps by ``spike_rad`` for one step (a jerk spike).
    seed : int, default=0

    Returns
    -------
    positions : ndarray of shape (n_steps, n_joints), radians
    timestamps_s : ndarray of shape (n_steps,), seconds from the first step
    """
    rng = np.random.default_rng(seed)
    timestamps_s = np.arange(n_steps, dtype=np.float64) / rate_hz
    if jitter_s > 0:
        noise = rng.normal(0.0, jitter_s, n_steps)
        noise[0] = 0.0
        timestamps_s = np.maximum.accumulate(timestamps_s + noise)
    frequency_hz = rng.uniform(0.2, 0.5, n_joints)
    phase = rng.uniform(0.0, 2 * np.pi, n_joints)
    positions = 0.5 * np.sin(2 * np.pi * frequency_hz * timestamps_s[:, None] + phase)
    if spike_step is not None:
        positions[spike_step] += spike_rad
    return positions, timestamps_s


def _ns(timestamps_s: NDArray[np.float64], start_ns: int) -> list[int]:
    return [start_ns + int(v) for v in np.round(np.asarray(timestamps_s) * 1e9)]


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write_json_mcap(
    path: Path,
    positions: NDArray[np.float64],
    timestamps_s: NDArray[np.float64],
    topic: str = "/robot/action",
    *,
    field: str = "data",
    state_positions: NDArray[np.float64] | None = None,
    state_timestamps_s: NDArray[np.float64] | None = None,
    state_topic: str = "/robot/joint_states",
    state_names: Sequence[str] = JOINT_NAMES,
    header_stamps_s: NDArray[np.float64] | None = None,
    metadata: Mapping[str, str] | None = None,
    start_ns: int = START_NS,
    writer_options: Mapping[str, Any] | None = None,
) -> Path:
    """A JSON-channel MCAP: ``positions[i]`` as ``{field: [...]}`` on ``topic`` at ``timestamps_s[i]``.

    Parameters
    ----------
    positions : ndarray of shape (n_messages, d)
    timestamps_s : ndarray of shape (n_messages,)
        Seconds from ``start_ns``; used as ``log_time``.
    state_positions : ndarray of shape (n_state_messages, k), optional
        Also write JSON ``sensor_msgs/msg/JointState`` messages (``name``, ``position``, and a
        header stamp equal to their log time) on ``state_topic`` at ``state_timestamps_s``
        (default: ``timestamps_s``).
    header_stamps_s : ndarray of shape (n_messages,), optional
        Give the ``topic`` messages a ``header.stamp`` at these times (seconds from ``start_ns``).
    metadata : mapping, optional
        Written as a metadata record named ``episode``.
    writer_options : mapping, optional
        Keyword options for ``mcap.writer.Writer`` (e.g. ``use_chunking=False``).
    """
    with open(path, "wb") as stream:
        writer = McapWriter(stream, **(writer_options or {}))
        writer.start(profile="", library="calibra-tests")
        schema = {"type": "object", "properties": {field: _VECTOR_SCHEMA["properties"]["data"]}}
        if header_stamps_s is not None:
            schema["properties"]["header"] = {"type": "object"}
        schema_id = writer.register_schema(
            "calibra/Vector", "jsonschema", json.dumps(schema).encode()
        )
        channel = writer.register_channel(topic, "json", schema_id)
        stamps = None if header_stamps_s is None else _ns(header_stamps_s, start_ns)
        for i, (ns, row) in enumerate(zip(_ns(timestamps_s, start_ns), positions, strict=True)):
            message = {field: [float(v) for v in row]}
            if stamps is not None:
                message["header"] = {"stamp": _stamp(stamps[i]), "frame_id": ""}
            writer.add_message(
                channel, log_time=ns, data=json.dumps(message).encode(), publish_time=ns
            )
        if state_positions is not None:
            state_schema = writer.register_schema(
                "sensor_msgs/msg/JointState", "jsonschema", json.dumps(_JOINT_STATE_SCHEMA).encode()
            )
            state_channel = writer.register_channel(state_topic, "json", state_schema)
            clock = timestamps_s if state_timestamps_s is None else state_timestamps_s
            for ns, row in zip(_ns(clock, start_ns), state_positions, strict=True):
                message = {
                    "header": {"stamp": _stamp(ns), "frame_id": "world"},
                    "name": list(state_names),
                    "position": [float(v) for v in row],
                }
                writer.add_message(
                    state_channel, log_time=ns, data=json.dumps(message).encode(), publish_time=ns
                )
        if metadata is not None:
            writer.add_metadata("episode", dict(metadata))
        writer.finish()
    return path


def write_jointstate_mcap(
    path: Path,
    positions: NDArray[np.float64],
    timestamps_s: NDArray[np.float64],
    names: Sequence[str] = JOINT_NAMES,
    topic: str = "/joint_states",
    *,
    log_delay_s: NDArray[np.float64] | float = 0.0,
    command_positions: NDArray[np.float64] | None = None,
    command_topic: str = "/joint_commands",
    start_ns: int = START_NS,
) -> Path:
    """A ROS 2 MCAP of CDR ``sensor_msgs/msg/JointState`` messages.

    ``header.stamp`` is ``timestamps_s[i]``; ``log_time`` is ``timestamps_s[i] + log_delay_s``
    (a transport delay, to check the loader prefers the header). With ``command_positions``
    (same length) a second JointState topic ``command_topic`` carries them as the action.
    """
    log_s = np.asarray(timestamps_s) + np.broadcast_to(log_delay_s, np.shape(timestamps_s))
    with open(path, "wb") as stream:
        writer = Ros2Writer(stream)
        schema = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF)
        series = [(topic, positions)]
        if command_positions is not None:
            series.append((command_topic, command_positions))
        for name, values in series:
            for stamp_ns, log_ns, row in zip(
                _ns(timestamps_s, start_ns), _ns(log_s, start_ns), values, strict=True
            ):
                message = {
                    "header": {"stamp": _stamp(stamp_ns), "frame_id": "base"},
                    "name": list(names),
                    "position": [float(v) for v in row],
                    "velocity": [],
                    "effort": [],
                }
                writer.write_message(name, schema, message, log_time=log_ns, publish_time=log_ns)
        writer.finish()
    return path


def write_twist_mcap(path: Path, n_messages: int = 10, topic: str = "/cmd_vel") -> Path:
    """A ROS 2 MCAP holding only CDR ``geometry_msgs/msg/Twist`` (a type calibra does not read)."""
    with open(path, "wb") as stream:
        writer = Ros2Writer(stream)
        schema = writer.register_msgdef("geometry_msgs/msg/Twist", TWIST_MSGDEF)
        for i in range(n_messages):
            vector = {"x": 0.1 * i, "y": 0.0, "z": 0.0}
            writer.write_message(
                topic, schema, {"linear": vector, "angular": vector}, log_time=START_NS + i
            )
        writer.finish()
    return path


def write_unusable_mcap(path: Path) -> Path:
    """An MCAP with a JSON text channel (no array field) and a protobuf channel."""
    with open(path, "wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="", library="calibra-tests")
        text_schema = json.dumps({"type": "object", "properties": {"data": {"type": "string"}}})
        text = writer.register_channel(
            "/log",
            "json",
            writer.register_schema("std_msgs/msg/String", "jsonschema", text_schema.encode()),
        )
        image = writer.register_channel(
            "/camera", "protobuf", writer.register_schema("foxglove.RawImage", "protobuf", b"\x00")
        )
        writer.add_message(
            text, log_time=START_NS, data=b'{"data": "hello"}', publish_time=START_NS
        )
        writer.add_message(image, log_time=START_NS, data=b"\x00\x01", publish_time=START_NS)
        writer.finish()
    return path


def truncate_file(path: Path, keep_fraction: float = 0.5) -> Path:
    """Cut a file to ``keep_fraction`` of its bytes in place (a recording cut off mid-write)."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep_fraction)])
    return path
