"""MCAP adapter on the four franka-teach smoke-test recordings (shared data)."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.formats.mcap import is_mcap, load_mcap
from tests.conftest import shared_dataset

pytestmark = pytest.mark.real_data

SUCCESS = "franka_teach_mcap/test_recordings/success"

# Facts read with mcap.reader (summary.statistics.channel_message_counts and the messages):
# each file has JSON channels /action (labelbox_robotics.Action, "data": 7 zeros),
# /joint_states (JSON sensor_msgs/msg/JointState, 9 positions: fr3_joint1..7 + 2 fingers),
# /robot_state, /tf, /vr_controller, /robot_description. /action and /joint_states carry the
# same number of messages with identical log_time; neither has a header stamp on /action, so
# log_time is the clock. Last step time = (last - first /action log_time) in ns / 1e9.
# file: (n_steps, last timestamp_s)
FACTS = {
    "trajectory_20250527_002946_00m00s.mcap": (5, 0.402192384),
    "trajectory_20250527_003358_00m02s.mcap": (4, 1.505967616),
    "trajectory_20250527_003442_00m02s.mcap": (4, 1.5072896),
    "trajectory_20250527_003848_00m00s.mcap": (3, 0.402092032),
}
JOINT_NAMES = (*(f"fr3_joint{i}" for i in range(1, 8)), "fr3_finger_joint1", "fr3_finger_joint2")


@pytest.mark.parametrize("name", sorted(FACTS))
def test_franka_recording_loads_with_pinned_facts(name):
    path = shared_dataset(f"{SUCCESS}/{name}")
    n_steps, last_s = FACTS[name]
    assert is_mcap(path)
    batch = load_mcap(path)
    assert batch.n_episodes == 1
    assert batch.action.shape == (n_steps, 7)
    assert batch.state.shape == (n_steps, 9)
    assert batch.state_names == JOINT_NAMES
    assert batch.timestamp_s[0] == 0.0
    assert batch.timestamp_s[-1] == pytest.approx(last_s, abs=1e-9)
    assert batch.fps_hz is None  # metadata records declare no rate
    assert not batch.timestamps_synthesized
    assert batch.source.version == "labelbox_robotics"  # MCAP header profile
    assert np.unique(batch.action).tolist() == [0.0]  # smoke tests: zero actions
    assert batch.warnings == ()


def test_franka_directory_is_four_episodes_in_name_order():
    batch = load_mcap(shared_dataset(SUCCESS))
    assert batch.episode_index.tolist() == [0, 1, 2, 3]
    assert batch.lengths.tolist() == [FACTS[n][0] for n in sorted(FACTS)]


def test_franka_joint1_moves_in_the_two_second_recording():
    # /joint_states position[0] in trajectory_20250527_003358_00m02s.mcap: 0.0, 0.1, 0.1, 0.0
    batch = load_mcap(shared_dataset(f"{SUCCESS}/trajectory_20250527_003358_00m02s.mcap"))
    np.testing.assert_allclose(batch.state[:, 0], [0.0, 0.1, 0.1, 0.0], atol=1e-7)
