"""Delta / velocity control: holding still (zero or repeated commands) is not a fault."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.batch import DatasetSource
from calibra_engine.formats.hdf5_env import control_mode as _control_mode
from tests.conftest import shared_dataset
from tests.strategies import batch_from_episodes, smooth_actions


def _held_still_batch():
    rng = np.random.default_rng(4)
    episodes = [smooth_actions(rng, 150, 3).astype(np.float32) for _ in range(8)]
    episodes[3][40:80] = 0.0  # 40 all-zero commands
    episodes[5][60:110] = episodes[5][60]  # 50 repeated commands
    return batch_from_episodes(episodes)


@pytest.mark.parametrize(
    ("control", "expected"),
    [
        (None, {3: "zeroed_block", 5: "frozen_block"}),
        ("position", {3: "zeroed_block", 5: "frozen_block"}),
        ("delta", {}),
        ("velocity", {}),
    ],
)
def test_zero_and_repeated_commands_are_faults_only_under_position_control(control, expected):
    batch = _held_still_batch()
    batch = replace(batch, source=DatasetSource("synthetic", "<memory>", None, control))
    report = audit_batch(batch, n_resamples=10)
    kinds = {e.episode_index: {f.kind for f in e.flags} for e in report.episodes}
    for position, kind in expected.items():
        assert kind in kinds[position], (control, kinds[position])
    if not expected:
        assert not any({"zeroed_block", "frozen_block"} & k for k in kinds.values()), kinds


def test_controller_configs_give_the_control_mode():
    assert _control_mode({"controller_configs": {"type": "OSC_POSE"}}) == "delta"
    assert (
        _control_mode({"controller_configs": {"type": "OSC_POSITION", "control_delta": False}})
        == "position"
    )
    assert _control_mode({"controller_configs": {"type": "JOINT_VELOCITY"}}) == "velocity"
    assert _control_mode({"controller_configs": {"type": "JOINT_POSITION"}}) == "delta"
    composite = {"controller_configs": {"body_parts": {"right": {"type": "OSC_POSE"}}}}
    assert _control_mode(composite) == "delta"
    assert _control_mode({}) is None
    assert _control_mode({"controller_configs": {"type": "JOINT_TORQUE"}}) is None


@pytest.mark.real_data
@pytest.mark.parametrize("task", ["lift", "wipe", "door", "stack", "pick-place", "nut-assembly"])
def test_robosuite_osc_demos_holding_still_are_not_faults(task):
    path = shared_dataset(
        f"robosuite_v1.0.1/robosuite/models/assets/demonstrations/{task}/panda/demo.hdf5"
    )
    from calibra_engine.formats.detect import load_dataset

    batch = load_dataset(path)
    assert batch.source.control == "delta"
    report = audit_batch(batch, n_resamples=10)
    kinds = {f.kind for e in report.episodes for f in e.flags}
    assert not {"frozen_block", "zeroed_block"} & kinds, kinds
