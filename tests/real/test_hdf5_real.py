"""HDF5 adapter on the six robosuite v1.0.1 Panda demonstration files (shared data)."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.errors import SchemaError
from calibra_engine.formats.hdf5 import is_hdf5, load_hdf5
from tests.conftest import shared_dataset

pytestmark = pytest.mark.real_data

DEMOS = "robosuite_v1.0.1/robosuite/models/assets/demonstrations"

# Facts read with h5py from each <task>/panda/demo.hdf5 (data/demo_*/actions and states shapes):
# every file holds one group, data/demo_1, with actions (n, d) and states (n, s) float64 of the
# same length. Wipe's action has no gripper dim (6 = OSC_POSE only); the others are 6 + gripper.
# task: (n_demos, total steps, action dim, state dim)
FACTS = {
    "door": (1, 261, 7, 23),
    "lift": (1, 412, 7, 32),
    "nut-assembly": (1, 1036, 7, 45),
    "pick-place": (1, 1482, 7, 71),
    "stack": (1, 532, 7, 45),
    "wipe": (1, 174, 6, 15),
}


@pytest.mark.parametrize("task", sorted(FACTS))
def test_robosuite_demo_loads_with_pinned_shape(task):
    path = shared_dataset(f"{DEMOS}/{task}/panda/demo.hdf5")
    n_demos, n_steps, action_dim, state_dim = FACTS[task]
    assert is_hdf5(path)
    batch = load_hdf5(path)
    assert batch.n_episodes == n_demos
    assert batch.n_steps == n_steps
    assert batch.action.shape == (n_steps, action_dim)
    assert batch.state.shape == (n_steps, state_dim)
    assert batch.episode_index.tolist() == [1]  # demo_1
    assert batch.source.version == "robosuite-1.0.0"  # data.attrs["repository_version"]
    # env_info declares no control_freq: robosuite's default 20 Hz, with a warning
    assert batch.fps_hz == 20.0
    assert batch.timestamps_synthesized
    assert any("no control frequency declared" in w for w in batch.warnings)
    assert ("gripper" in batch.action_names) == (action_dim == 7)


@pytest.mark.parametrize("task", sorted(FACTS))
def test_simulator_clock_in_states_confirms_the_20hz_default(task):
    # states[:, 0] is MuJoCo's sim time (MjSimState.flatten() starts with time); in these files
    # it advances by exactly 0.05 s per step (checked with np.diff), i.e. robosuite's 20 Hz.
    batch = load_hdf5(shared_dataset(f"{DEMOS}/{task}/panda/demo.hdf5"))
    sim_dt_s = np.diff(batch.state[:, 0].astype(np.float64))
    np.testing.assert_allclose(sim_dt_s, 1.0 / batch.fps_hz, atol=1e-4)  # float32 state
    np.testing.assert_allclose(np.diff(batch.timestamp_s), 0.05, rtol=0, atol=1e-12)


def test_lift_gripper_opens_and_closes():
    # h5py: np.unique(actions[:, -1]) of lift demo_1 is [-1.0, 1.0]
    batch = load_hdf5(shared_dataset(f"{DEMOS}/lift/panda/demo.hdf5"))
    assert np.unique(batch.extras["gripper"]).tolist() == [-1.0, 1.0]


def test_whole_demonstrations_directory_refuses_mixed_action_widths():
    # wipe (6 values per step) cannot share a batch with the 7-value tasks
    root = shared_dataset(DEMOS)
    with pytest.raises(SchemaError, match=r"found 6 in wipe/panda/demo\.hdf5 \(demo_1\)"):
        load_hdf5(root)
