"""HDF5 adapter on hand-written robomimic / robosuite files."""

from __future__ import annotations

import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.hdf5 import DEFAULT_CONTROL_FREQ_HZ, is_hdf5, load_hdf5
from tests.formats.hdf5_fixtures import (
    PROPRIOCEPTION_KEYS,
    write_robomimic_hdf5,
    write_robosuite03_hdf5,
    write_robosuite1_hdf5,
)


def _f32(*arrays: np.ndarray) -> np.ndarray:
    return np.concatenate(arrays).astype(np.float32)


# -- robomimic ---------------------------------------------------------------------------------
def test_robomimic_demos_sorted_numerically_with_actions_and_proprioception(tmp_path):
    written = write_robomimic_hdf5(tmp_path / "lift.hdf5")  # demos 10, 2, 1 of 40, 25, 30 steps
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.episode_index.tolist() == [1, 2, 10]  # numeric, not h5py's 1, 10, 2
    assert batch.lengths.tolist() == [30, 25, 40]
    order = ["demo_1", "demo_2", "demo_10"]
    np.testing.assert_array_equal(batch.action, _f32(*(written[d]["actions"] for d in order)))
    keys = sorted(
        PROPRIOCEPTION_KEYS
    )  # eef_pos, eef_quat, gripper_qpos, joint_pos; no object/image
    expected_state = [np.concatenate([written[d][k] for k in keys], axis=1) for d in order]
    np.testing.assert_array_equal(batch.state, _f32(*expected_state))
    assert batch.state.shape[1] == 3 + 4 + 2 + 7
    assert batch.state_names[:4] == (
        "robot0_eef_pos_0",
        "robot0_eef_pos_1",
        "robot0_eef_pos_2",
        "robot0_eef_quat_0",
    )
    assert batch.source.version == "robomimic"


def test_robomimic_declared_control_freq_synthesizes_timestamps(tmp_path):
    write_robomimic_hdf5(tmp_path / "lift.hdf5", control_freq_hz=10.0)
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.fps_hz == 10.0
    assert batch.timestamps_synthesized
    # episode 2 (demo_10) starts at row 30 + 25 = 55: steps 0, 1, 2 at 10 Hz -> 0.0, 0.1, 0.2 s
    np.testing.assert_allclose(batch.timestamp_s[55:58], [0.0, 0.1, 0.2], rtol=0, atol=1e-12)
    assert batch.timestamp_s[29] == pytest.approx(2.9)  # last step of demo_1
    assert not any("control frequency" in w for w in batch.warnings)


def test_robomimic_gripper_is_last_action_dim_for_osc_pose(tmp_path):
    written = write_robomimic_hdf5(tmp_path / "lift.hdf5")
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.action_names == (*(f"action_{i}" for i in range(6)), "gripper")
    np.testing.assert_array_equal(
        batch.extras["gripper"][:30, 0], written["demo_1"]["actions"][:, 6]
    )
    # the fixture's gripper is -1 for the first half of each demo, +1 after: demo_1 -> 15 x -1
    assert int((batch.extras["gripper"][:30] == -1).sum()) == 15


def test_robomimic_without_gripper_dim_names_all_dims_action(tmp_path):
    write_robomimic_hdf5(tmp_path / "lift.hdf5", action_dim=6)  # OSC_POSE takes 6: no gripper
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.action_names == tuple(f"action_{i}" for i in range(6))
    assert "gripper" not in batch.extras


@pytest.mark.parametrize("state_key", ["robot0_eef_pos", "obs/robot0_eef_pos"])
def test_state_key_selects_one_obs_key(tmp_path, state_key):
    written = write_robomimic_hdf5(tmp_path / "lift.hdf5")
    batch = load_hdf5(tmp_path / "lift.hdf5", state_key=state_key)
    expected = _f32(*(written[d]["robot0_eef_pos"] for d in ["demo_1", "demo_2", "demo_10"]))
    np.testing.assert_array_equal(batch.state, expected)


def test_action_key_concatenates_and_infers_no_gripper(tmp_path):
    written = write_robomimic_hdf5(tmp_path / "lift.hdf5", demo_lengths={4: 12})
    batch = load_hdf5(tmp_path / "lift.hdf5", action_key="robot0_eef_pos,robot0_gripper_qpos")
    expected = np.concatenate(
        [written["demo_4"]["robot0_eef_pos"], written["demo_4"]["robot0_gripper_qpos"]], axis=1
    )
    np.testing.assert_array_equal(batch.action, expected.astype(np.float32))
    assert batch.extras == {}


def test_image_key_as_action_is_refused(tmp_path):
    write_robomimic_hdf5(tmp_path / "lift.hdf5", demo_lengths={1: 5})
    with pytest.raises(SchemaError, match=r"agentview_image.*\(5, 8, 8, 3\)"):
        load_hdf5(tmp_path / "lift.hdf5", action_key="agentview_image")


def test_missing_control_freq_uses_default_with_warning(tmp_path):
    write_robomimic_hdf5(tmp_path / "lift.hdf5", control_freq_hz=None)
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.fps_hz == DEFAULT_CONTROL_FREQ_HZ == 20.0
    assert batch.timestamp_s[1] == pytest.approx(0.05)
    assert any("no control frequency declared in lift.hdf5" in w for w in batch.warnings)


def test_image_like_proprioception_key_is_skipped(tmp_path):
    written = write_robomimic_hdf5(tmp_path / "lift.hdf5", demo_lengths={1: 6})
    with h5py.File(tmp_path / "lift.hdf5", "a") as h5:
        h5["data/demo_1/obs/robot0_joint_vel"] = np.zeros((6, 4, 4))  # ndim 3: never read
    batch = load_hdf5(tmp_path / "lift.hdf5")
    assert batch.state.shape == (6, 16)  # still eef_pos 3 + eef_quat 4 + gripper 2 + joint_pos 7
    np.testing.assert_array_equal(
        batch.state[:, :3], written["demo_1"]["robot0_eef_pos"].astype(np.float32)
    )


# -- robosuite 0.3 / 1.x ------------------------------------------------------------------------
def test_robosuite03_action_is_joint_velocities_then_gripper(tmp_path):
    written = write_robosuite03_hdf5(tmp_path / "demo.hdf5")  # demos 1, 2, 3: 20, 15, 12 steps
    batch = load_hdf5(tmp_path / "demo.hdf5")
    demo = written["demo_2"]
    expected = np.concatenate([demo["joint_velocities"], demo["gripper_actuations"]], axis=1)
    np.testing.assert_array_equal(batch.action[20:35], expected.astype(np.float32))
    assert batch.action_names[-1] == "gripper"
    assert batch.action.shape == (47, 8)
    np.testing.assert_array_equal(batch.state[20:35], demo["states"].astype(np.float32))
    assert batch.source.version == "robosuite-0.3"


def test_robosuite03_states_only_demo_is_skipped_and_named(tmp_path):
    write_robosuite03_hdf5(tmp_path / "demo.hdf5", states_only=[2])
    batch = load_hdf5(tmp_path / "demo.hdf5")
    assert batch.episode_index.tolist() == [1, 3]
    assert batch.lengths.tolist() == [20, 12]
    assert any("skipped 1 demo(s) without actions" in w and "demo_2" in w for w in batch.warnings)


def test_robosuite03_all_states_only_is_an_error_naming_the_opt_in(tmp_path):
    written = write_robosuite03_hdf5(tmp_path / "demo.hdf5", states_only=[1, 2, 3])
    with pytest.raises(SchemaError, match=r"no demo has one .*--action-key states"):
        load_hdf5(tmp_path / "demo.hdf5")
    batch = load_hdf5(tmp_path / "demo.hdf5", action_key="states")  # the explicit opt-in
    assert batch.action.shape == (47, 15)  # states: 2 * 7 joints + 1
    np.testing.assert_array_equal(batch.action[:20], written["demo_1"]["states"].astype(np.float32))
    assert batch.action_names[0] == "action_0"


def test_cli_states_only_file_exits_2_and_the_opt_in_passes_through(tmp_path, capsys):
    from calibra_engine.cli import main

    write_robosuite03_hdf5(tmp_path / "demo.hdf5", states_only=[1, 2, 3])
    assert main(["audit", str(tmp_path / "demo.hdf5")]) == 2
    err = capsys.readouterr().err
    assert "--action-key states" in err and "Traceback" not in err
    assert main(["audit", str(tmp_path / "demo.hdf5"), "--action-key", "states", "--json"]) == 0
    assert '"action_dims": 15' in capsys.readouterr().out


def test_robosuite1_layout_and_version(tmp_path):
    written = write_robosuite1_hdf5(tmp_path / "demo.hdf5")
    batch = load_hdf5(tmp_path / "demo.hdf5")
    np.testing.assert_array_equal(
        batch.action[16:], written["demo_2"]["actions"].astype(np.float32)
    )
    assert batch.source.version == "robosuite-1.0.0"
    assert batch.fps_hz == 20.0
    assert batch.action_names[-1] == "gripper"  # OSC_POSE (6) + 1


# -- directories -------------------------------------------------------------------------------
def test_directory_appends_files_in_sorted_order_and_renumbers(tmp_path):
    (tmp_path / "b").mkdir()
    write_robosuite1_hdf5(tmp_path / "b" / "demo.hdf5", demo_lengths={3: 7})
    write_robosuite1_hdf5(tmp_path / "a.hdf5", demo_lengths={5: 4, 6: 6})
    calls = []
    batch = load_hdf5(tmp_path, progress=lambda done, total: calls.append((done, total)))
    assert batch.lengths.tolist() == [4, 6, 7]  # a.hdf5 before b/demo.hdf5
    assert batch.episode_index.tolist() == [0, 1, 2]
    assert calls == [(1, 3), (2, 3), (3, 3)]
    renumbered = [w for w in batch.warnings if "renumbered" in w]
    assert renumbered == [
        "episode_index renumbered 0..2 across files: a.hdf5 (2 demos), b/demo.hdf5 (1 demos)"
    ]


def test_directory_action_width_mismatch_names_file(tmp_path):
    write_robosuite1_hdf5(tmp_path / "a.hdf5")  # 7 action values
    write_robosuite03_hdf5(tmp_path / "b.hdf5", n_joints=3)  # 3 joint velocities + 1 gripper
    with pytest.raises(
        SchemaError, match=r"expected 7 action values .* found 4 in b.hdf5 \(demo_1\)"
    ):
        load_hdf5(tmp_path)


def test_directory_with_different_state_widths_drops_state(tmp_path):
    write_robosuite1_hdf5(tmp_path / "a.hdf5")  # 7 actions, 10 states
    write_robosuite03_hdf5(tmp_path / "b.hdf5", n_joints=6)  # 6 + 1 = 7 actions, 2*6+1 = 13 states
    batch = load_hdf5(tmp_path)
    assert batch.state is None
    assert any("different state widths [10, 13]" in w for w in batch.warnings)


def test_is_hdf5(tmp_path):
    write_robosuite1_hdf5(tmp_path / "x.h5")
    (tmp_path / "notes.txt").write_text("hello")
    assert is_hdf5(tmp_path / "x.h5")
    assert is_hdf5(tmp_path)
    assert not is_hdf5(tmp_path / "notes.txt")
    (tmp_path / "x.h5").unlink()
    assert not is_hdf5(tmp_path)


@settings(max_examples=15)
@given(st.sets(st.integers(0, 300), min_size=1, max_size=8))
def test_episode_index_follows_demo_numbers_in_numeric_order(numbers):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demo.hdf5"
        write_robosuite1_hdf5(path, demo_lengths={n: 2 + n % 3 for n in numbers})
        batch = load_hdf5(path)
    assert batch.episode_index.tolist() == sorted(numbers)
    assert batch.lengths.tolist() == [2 + n % 3 for n in sorted(numbers)]


# -- bad input ---------------------------------------------------------------------------------
def test_not_hdf5_names_the_file(tmp_path):
    (tmp_path / "broken.hdf5").write_bytes(b"this is not hdf5" * 10)
    with pytest.raises(DatasetError, match=r"broken\.hdf5 is not HDF5"):
        load_hdf5(tmp_path / "broken.hdf5")


def test_truncated_hdf5_names_the_file(tmp_path):
    write_robosuite1_hdf5(tmp_path / "cut.hdf5", demo_lengths={1: 2000})
    data = (tmp_path / "cut.hdf5").read_bytes()
    (tmp_path / "cut.hdf5").write_bytes(data[: len(data) // 2])  # signature kept, rest cut
    with pytest.raises(DatasetError, match=r"cut\.hdf5 is truncated or corrupt"):
        load_hdf5(tmp_path / "cut.hdf5")


def test_missing_file_names_it(tmp_path):
    with pytest.raises(DatasetError, match=r"expected an HDF5 file at nope\.hdf5; found nothing"):
        load_hdf5(tmp_path / "nope.hdf5")


def test_missing_data_group_lists_top_level_keys(tmp_path):
    with h5py.File(tmp_path / "x.hdf5", "w") as h5:
        h5.create_dataset("actions", data=np.zeros((3, 2)))
        h5.create_group("meta")
    with pytest.raises(
        SchemaError, match=r"'data' group in x\.hdf5; found keys \['actions', 'meta'\]"
    ):
        load_hdf5(tmp_path / "x.hdf5")


def test_action_width_mismatch_names_demo_and_widths(tmp_path):
    write_robosuite1_hdf5(tmp_path / "x.hdf5", demo_lengths={1: 5, 2: 5})
    with h5py.File(tmp_path / "x.hdf5", "a") as h5:
        del h5["data/demo_2/actions"]
        h5["data/demo_2/actions"] = np.zeros((5, 6))
    with pytest.raises(
        SchemaError, match=r"expected 7 action values .* found 6 in x\.hdf5 \(demo_2\)"
    ):
        load_hdf5(tmp_path / "x.hdf5")


def test_empty_demo_names_the_demo(tmp_path):
    write_robosuite1_hdf5(tmp_path / "x.hdf5", demo_lengths={1: 5, 3: 0})
    with pytest.raises(EpisodeError, match=r"x\.hdf5 \(demo_3\); found 0") as info:
        load_hdf5(tmp_path / "x.hdf5")
    assert info.value.episode_index == 3


def test_object_and_vlen_datasets_are_never_read(tmp_path):
    write_robosuite1_hdf5(tmp_path / "x.hdf5", demo_lengths={1: 3})
    with h5py.File(tmp_path / "x.hdf5", "a") as h5:
        del h5["data/demo_1/actions"]
        h5.create_dataset("data/demo_1/actions", data=["a", "b", "c"], dtype=h5py.string_dtype())
        h5.create_dataset("data/demo_1/blob", (3,), dtype=h5py.vlen_dtype(np.float64))
    with pytest.raises(SchemaError, match=r"numeric dataset 'actions' .* dtype object"):
        load_hdf5(tmp_path / "x.hdf5")
    with pytest.raises(SchemaError, match=r"numeric dataset 'blob'"):
        load_hdf5(tmp_path / "x.hdf5", action_key="blob")


def test_demo_without_any_known_dataset(tmp_path):
    with h5py.File(tmp_path / "x.hdf5", "w") as h5:
        h5.create_dataset("data/demo_1/rewards", data=np.zeros(4))
    with pytest.raises(SchemaError, match=r"x\.hdf5 \(demo_1\); found \['rewards'\]"):
        load_hdf5(tmp_path / "x.hdf5")
