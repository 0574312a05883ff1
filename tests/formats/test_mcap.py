"""MCAP adapter on written JSON and ROS 2 CDR recordings."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.errors import DatasetError, SchemaError
from calibra_engine.formats.mcap import is_mcap, load_mcap
from tests.formats.mcap_fixtures import (
    JOINT_NAMES,
    joint_trajectory,
    truncate_file,
    write_jointstate_mcap,
    write_json_mcap,
    write_twist_mcap,
    write_unusable_mcap,
)


def _reference_previous_rows(action_s: np.ndarray, state_s: np.ndarray) -> list[int]:
    """Slow, obvious alignment: the last state at or before each action, else the first."""
    rows = []
    for t in action_s:
        before = [j for j, s in enumerate(state_s) if s <= t]
        rows.append(before[-1] if before else 0)
    return rows


# -- JSON channels ------------------------------------------------------------------------------
def test_json_action_round_trip_exact_and_in_seconds(tmp_path):
    positions, timestamps_s = joint_trajectory(400, rate_hz=50.0)
    write_json_mcap(tmp_path / "ep.mcap", positions, timestamps_s)
    batch = load_mcap(tmp_path / "ep.mcap")
    assert batch.n_episodes == 1
    np.testing.assert_array_equal(batch.action, positions.astype(np.float32))
    # i / 50 s is a whole number of ns, so the ns -> s conversion is exact to float64 rounding
    np.testing.assert_allclose(batch.timestamp_s, np.arange(400) / 50.0, rtol=0, atol=1e-12)
    assert batch.timestamp_s.dtype == np.float64
    assert batch.timestamp_s[-1] == pytest.approx(399 / 50)
    assert batch.fps_hz is None
    assert not batch.timestamps_synthesized
    assert batch.state is None
    assert batch.action_names == tuple(f"action_{i}" for i in range(7))


def test_json_jittered_clock_and_spike_survive(tmp_path):
    positions, timestamps_s = joint_trajectory(400, jitter_s=0.002, spike_step=200, seed=3)
    write_json_mcap(tmp_path / "ep.mcap", positions, timestamps_s)
    batch = load_mcap(tmp_path / "ep.mcap")
    # ns rounding of each written time: at most 0.5 ns off
    np.testing.assert_allclose(batch.timestamp_s, timestamps_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(batch.action[200], positions[200].astype(np.float32))
    jump = np.abs(np.diff(batch.action[198:203, 0].astype(np.float64)))
    assert jump.argmax() in (1, 2)  # into or out of the spike at step 200


def test_state_aligned_to_latest_previous_message(tmp_path):
    positions, timestamps_s = joint_trajectory(100, rate_hz=50.0)
    state_s = np.arange(200) / 100.0 + 0.003  # 100 Hz, 3 ms late: step 0 has no earlier state
    state = np.arange(200 * 7, dtype=np.float64).reshape(200, 7)
    write_json_mcap(
        tmp_path / "ep.mcap",
        positions,
        timestamps_s,
        state_positions=state,
        state_timestamps_s=state_s,
    )
    batch = load_mcap(tmp_path / "ep.mcap")
    expected_rows = _reference_previous_rows(timestamps_s, state_s)
    # hand check: action at 0.04 s -> latest state at 0.033 s, row 3
    assert expected_rows[:3] == [0, 1, 3]
    np.testing.assert_array_equal(batch.state, state[expected_rows].astype(np.float32))
    assert batch.state_names == JOINT_NAMES
    assert any("1 action step(s) precede the first state" in w for w in batch.warnings)


def test_header_stamps_preferred_over_log_time(tmp_path):
    positions, clean_s = joint_trajectory(50, rate_hz=50.0)
    delayed_s = clean_s + np.linspace(0.001, 0.009, 50)  # transport delay in log_time
    write_json_mcap(tmp_path / "ep.mcap", positions, delayed_s, header_stamps_s=clean_s)
    batch = load_mcap(tmp_path / "ep.mcap")
    np.testing.assert_allclose(batch.timestamp_s, clean_s, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "options",
    [
        {"use_chunking": False},  # no chunk index: read linearly
        {"repeat_channels": False, "repeat_schemas": False, "use_statistics": False},
    ],
)
def test_files_without_indexes_or_summary_channels_load(tmp_path, options):
    positions, timestamps_s = joint_trajectory(40)
    write_json_mcap(
        tmp_path / "ep.mcap",
        positions,
        timestamps_s,
        state_positions=positions[::-1],
        writer_options=options,
    )
    batch = load_mcap(tmp_path / "ep.mcap")
    np.testing.assert_array_equal(batch.action, positions.astype(np.float32))
    np.testing.assert_array_equal(batch.state, positions[::-1].astype(np.float32))


def test_metadata_fps_and_explicit_topic_keys(tmp_path):
    positions, timestamps_s = joint_trajectory(30, rate_hz=30.0)
    write_json_mcap(
        tmp_path / "ep.mcap",
        positions,
        timestamps_s,
        topic="/teleop/target",  # neither 'action' nor 'command'
        field="joint_positions",
        metadata={"fps_hz": "30", "operator": "a"},
    )
    batch = load_mcap(tmp_path / "ep.mcap", action_key="/teleop/target")
    assert batch.fps_hz == 30.0
    np.testing.assert_array_equal(batch.action, positions.astype(np.float32))
    with pytest.raises(SchemaError, match=r"expected topic /nope in ep\.mcap; found \['/teleop"):
        load_mcap(tmp_path / "ep.mcap", state_key="/nope")


def test_jointstate_schema_preferred_over_other_state_topics(tmp_path):
    # "/arm/state" sorts first and matches "state", but /robot/joint_states is a JointState
    vector, timestamps_s = joint_trajectory(20, n_joints=3)
    joints, _ = joint_trajectory(20, seed=1)
    write_json_mcap(
        tmp_path / "ep.mcap", vector, timestamps_s, topic="/arm/state", state_positions=joints
    )
    batch = load_mcap(tmp_path / "ep.mcap")
    np.testing.assert_array_equal(batch.action, joints.astype(np.float32))  # no action topic
    assert batch.state_names == JOINT_NAMES
    assert any("joint states on /robot/joint_states" in w for w in batch.warnings)


# -- ROS 2 CDR --------------------------------------------------------------------------------
def test_cdr_jointstate_only_becomes_action_with_warning(tmp_path):
    positions, timestamps_s = joint_trajectory(400, rate_hz=50.0)
    write_jointstate_mcap(tmp_path / "js.mcap", positions, timestamps_s, log_delay_s=0.004)
    batch = load_mcap(tmp_path / "js.mcap")
    np.testing.assert_array_equal(batch.action, positions.astype(np.float32))
    np.testing.assert_array_equal(batch.state, positions.astype(np.float32))
    assert batch.action_names == JOINT_NAMES == batch.state_names
    # header stamps (not the 4 ms-late log_time) give the clock
    np.testing.assert_allclose(batch.timestamp_s, np.arange(400) / 50.0, rtol=0, atol=1e-12)
    assert batch.source.version == "ros2"
    assert any("using the joint states on /joint_states as the action" in w for w in batch.warnings)


def test_cdr_command_topic_is_the_action(tmp_path):
    positions, timestamps_s = joint_trajectory(60, rate_hz=50.0)
    commands = positions + 0.01
    write_jointstate_mcap(tmp_path / "js.mcap", positions, timestamps_s, command_positions=commands)
    batch = load_mcap(tmp_path / "js.mcap")
    np.testing.assert_array_equal(batch.action, commands.astype(np.float32))
    np.testing.assert_array_equal(batch.state, positions.astype(np.float32))  # same clock
    assert batch.warnings == ()


# -- directories ------------------------------------------------------------------------------
def test_directory_is_one_episode_per_file_sorted_recursively(tmp_path):
    (tmp_path / "day2").mkdir()
    for name, n_steps in [("day2/a.mcap", 5), ("b.mcap", 7), ("a.mcap", 3)]:
        positions, timestamps_s = joint_trajectory(n_steps)
        write_json_mcap(tmp_path / name, positions, timestamps_s)
    calls = []
    batch = load_mcap(tmp_path, progress=lambda done, total: calls.append((done, total)))
    assert batch.lengths.tolist() == [3, 7, 5]  # a.mcap, b.mcap, day2/a.mcap
    assert batch.episode_index.tolist() == [0, 1, 2]
    assert calls == [(1, 3), (2, 3), (3, 3)]
    assert batch.timestamp_s[3] == 0.0  # each episode's clock starts at its first step


def test_directory_width_mismatch_names_file(tmp_path):
    write_json_mcap(tmp_path / "a.mcap", *joint_trajectory(5))
    write_json_mcap(tmp_path / "b.mcap", *joint_trajectory(5, n_joints=6))
    with pytest.raises(
        SchemaError, match=r"expected 7 action values .*a\.mcap.*found 6 in b\.mcap"
    ):
        load_mcap(tmp_path)


def test_is_mcap(tmp_path):
    write_json_mcap(tmp_path / "a.mcap", *joint_trajectory(5))
    (tmp_path / "x.bin").write_bytes(b"\x89MCAP0\r\nrest")
    (tmp_path / "y.bin").write_bytes(b"PAR1")
    assert is_mcap(tmp_path / "a.mcap")
    assert is_mcap(tmp_path / "x.bin")  # magic without the suffix
    assert not is_mcap(tmp_path / "y.bin")
    assert is_mcap(tmp_path)
    assert not is_mcap(tmp_path / "missing.mcap")


@settings(max_examples=20)
@given(
    st.lists(st.integers(0, 2_000), min_size=1, max_size=30, unique=True),
    st.lists(st.integers(0, 2_000), min_size=1, max_size=30, unique=True),
)
def test_alignment_matches_reference_loop(action_ms, state_ms):
    action_s, state_s = np.sort(action_ms) / 1000.0, np.sort(state_ms) / 1000.0
    state = np.arange(state_s.size * 2, dtype=np.float64).reshape(-1, 2)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ep.mcap"
        write_json_mcap(
            path,
            np.zeros((action_s.size, 2)),
            action_s,
            state_positions=state,
            state_timestamps_s=state_s,
            state_names=("a", "b"),
        )
        batch = load_mcap(path)
    rows = _reference_previous_rows(action_s, state_s)
    np.testing.assert_array_equal(batch.state, state[rows].astype(np.float32))


# -- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("keep_fraction", [0.5, 0.9, 0.02])
def test_truncated_file_names_it(tmp_path, keep_fraction):
    write_json_mcap(tmp_path / "ep.mcap", *joint_trajectory(400))
    truncate_file(tmp_path / "ep.mcap", keep_fraction)
    with pytest.raises(DatasetError, match=r"ep\.mcap is truncated or corrupt"):
        load_mcap(tmp_path / "ep.mcap")


def test_not_mcap_names_it(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"definitely not an mcap file" * 20)
    with pytest.raises(DatasetError, match=r"junk\.mcap is truncated or corrupt.*InvalidMagic"):
        load_mcap(tmp_path / "junk.mcap")


def test_no_usable_channel_lists_topics_and_schemas(tmp_path):
    write_unusable_mcap(tmp_path / "u.mcap")
    with pytest.raises(
        SchemaError,
        match=r"in u\.mcap; found \['/camera \(protobuf, foxglove\.RawImage\)', "
        r"'/log \(json, std_msgs/msg/String\)'\]",
    ):
        load_mcap(tmp_path / "u.mcap")


def test_unsupported_cdr_type_is_listed(tmp_path):
    write_twist_mcap(tmp_path / "twist.mcap")
    with pytest.raises(SchemaError, match=r"found \['/cmd_vel \(cdr, geometry_msgs/msg/Twist\)'\]"):
        load_mcap(tmp_path / "twist.mcap")
    with pytest.raises(
        SchemaError,
        match=r"/cmd_vel \(cdr, geometry_msgs/msg/Twist\) in twist\.mcap is not supported.*"
        r"sensor_msgs/msg/JointState",
    ):
        load_mcap(tmp_path / "twist.mcap", action_key="/cmd_vel")


def test_width_change_within_topic_names_message(tmp_path):
    rows = [np.zeros(7)] * 3 + [np.zeros(6)]  # the writer takes any sequence of rows
    write_json_mcap(tmp_path / "ep.mcap", rows, np.arange(4) / 50.0)
    with pytest.raises(
        SchemaError, match=r"/robot/action in ep\.mcap; found 7 then 6 at message 3"
    ):
        load_mcap(tmp_path / "ep.mcap")
