"""LeRobot adapter on the shared real datasets: pinned facts read independently with pyarrow.

Pinned values were read with plain pyarrow (``pq.read_table(...).column(...).to_numpy()``)
from the first data file of each dataset; float32 values are compared after float32 rounding.
"""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from calibra_engine.formats.detect import detect_format, load_dataset
from calibra_engine.formats.lerobot.read import load_lerobot
from tests.conftest import shared_dataset

pytestmark = pytest.mark.real_data


def f32(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


def test_so101_record_test_v3():
    root = shared_dataset("so101_record_test")
    batch = load_lerobot(root)
    assert (batch.n_episodes, batch.n_steps) == (4, 1492)
    assert (batch.source.version, batch.fps_hz) == ("v3.0", 30.0)
    np.testing.assert_array_equal(batch.lengths, [373, 374, 372, 373])  # np.unique counts
    assert batch.action.shape == (1492, 6) and batch.state.shape == (1492, 6)
    # float32 timestamps 0, 1/30, 2/30 widened to float64
    np.testing.assert_array_equal(batch.timestamp_s[:3], f32([0.0, 1 / 30, 2 / 30]))
    np.testing.assert_array_equal(
        batch.action[0, :3], f32([-6.891271114, -98.282913208, 99.639480591])
    )
    assert batch.action[-1, -1] == f32(2.41351580619812)
    assert batch.action_names[5] == "gripper.pos"
    np.testing.assert_array_equal(batch.extras["gripper"][:, 0], batch.action[:, 5])
    np.testing.assert_array_equal(batch.task_index, [0, 0, 0, 0])
    assert batch.warnings == ()


def test_g1_inspire_v21_nested_names():
    root = shared_dataset("g1_inspire_lerobot")
    batch = load_lerobot(root)
    assert (batch.n_episodes, batch.n_steps) == (100, 35965)
    assert (batch.source.version, batch.fps_hz) == ("v2.1", 30.0)
    assert batch.action.shape[1] == 26 and batch.state.shape[1] == 26
    np.testing.assert_array_equal(batch.episode_index, np.arange(100))
    assert batch.lengths[0] == 479 and batch.lengths[99] == 265
    np.testing.assert_array_equal(
        batch.action[0, :3], f32([-0.6934276819, 0.3843894601, -0.4302212298])
    )
    # episode 99 starts at row 35965 - 265
    np.testing.assert_array_equal(
        batch.action[35965 - 265, :3], f32([-0.6301391721, 0.4436267614, -0.4862564504])
    )
    assert batch.action_names[:2] == ("kLeftShoulderPitch", "kLeftShoulderRoll")  # from [[...]]
    assert batch.warnings == ()


def test_so101_bimanual_cloth_list_double_columns():
    root = shared_dataset("so101_bimanual_cloth/dataset")
    batch = load_lerobot(root)
    assert (batch.n_episodes, batch.n_steps) == (25, 5541)
    assert batch.fps_hz == 20.0
    assert batch.action.shape[1] == 12 and batch.action.dtype == np.float32
    assert batch.lengths[0] == 348
    # float64 timestamps kept exactly
    np.testing.assert_array_equal(
        batch.timestamp_s[:3], [0.0, 0.054999999701976776, 0.11010000109672546]
    )
    np.testing.assert_array_equal(batch.action[0, :3], [2007.0, 1498.0, 2343.0])
    assert batch.task_index is None  # no task_index column in these files
    # data/metadata/*.json files are ignored; info.json's float32 / 20 Hz disagree with the data
    assert batch.warnings == (
        "info.json declares features['action'] dtype 'float32'; the data stores float64 "
        "(using the data)",
        "info.json declares features['observation.state'] dtype 'float32'; the data stores "
        "float64 (using the data)",
        "info.json declares fps 20; the timestamps step at a median 0.055 s (18.18 Hz)",
    )


def test_piper_act_pickplace_v3_action_and_state_widths_differ():
    root = shared_dataset("piper_act_pickplace/dataset")
    batch = load_lerobot(root)
    assert (batch.n_episodes, batch.n_steps) == (55, 13331)
    assert (batch.source.version, batch.fps_hz) == ("v3.0", 15.0)
    assert batch.action.shape[1] == 6 and batch.state.shape[1] == 7
    np.testing.assert_array_equal(batch.timestamp_s[:3], f32([0.0, 1 / 15, 2 / 15]))
    np.testing.assert_array_equal(
        batch.action[0, :3], f32([-9.186813354, -102.153846741, 96.659339905])
    )
    # file-002.parquet starts at episode 50; its first row, read directly
    table = pq.read_table(root / "data" / "chunk-000" / "file-002.parquet", columns=["action"])
    first = table.column("action").combine_chunks().flatten().to_numpy()[:6]
    np.testing.assert_array_equal(batch.action[batch.offsets[50]], first)
    assert batch.state_names[-1] == "gripper.pos" and batch.action_names[-1] == "gripper.pos"
    np.testing.assert_array_equal(batch.extras["gripper"][:, 0], batch.action[:, 5])
    assert batch.warnings == ()


def test_detect_and_load_dataset_on_real_roots():
    root = shared_dataset("so101_record_test")
    assert detect_format(root) == "lerobot"
    assert load_dataset(root).n_steps == 1492
