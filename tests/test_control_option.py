"""``--control``: what the actions command, for sources that do not declare it (LeRobot).

Frozen and zeroed blocks are faults of position targets; for per-step deltas or velocities an
all-zero or repeated command is the robot holding still. A LeRobot file cannot say which, so
the user can, and the report says when its verdicts rest on the assumption.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.audit.dataset_warnings import (
    CONTROL_HINT_SHARE,
    HOLD_STILL_FLAGS,
    control_warnings,
)
from calibra_engine.cli import main
from calibra_engine.errors import OptionError
from calibra_engine.formats import load_dataset
from calibra_engine.formats.detect import with_control
from calibra_engine.formats.lerobot.write import write_lerobot_v3
from calibra_engine.reports.report import EpisodeResult, Flag
from tests.strategies import batch_from_episodes

N_EPISODES = 12


def _velocity_episode(seed: int) -> np.ndarray:
    """A teleop velocity command: two smooth pushes with the robot held still between them."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 40)
    push = np.sin(np.pi * t)[:, None] * rng.uniform(0.5, 1.5, size=(1, 4))
    still = np.zeros((30, 4))  # zero velocity: hold still (a zeroed block if positions)
    return np.concatenate([push, still, -0.8 * push])


@pytest.fixture(scope="module")
def velocity_dataset(tmp_path_factory) -> Path:
    batch = batch_from_episodes([_velocity_episode(seed) for seed in range(N_EPISODES)])
    return write_lerobot_v3(batch, tmp_path_factory.mktemp("velocity") / "ds")


def _audit_json(*args: str, capsys) -> dict:
    assert main(["audit", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _hold_still_flagged(report: dict) -> int:
    return sum(any(f["kind"] in HOLD_STILL_FLAGS for f in e["flags"]) for e in report["episodes"])


def test_undeclared_velocity_commands_are_judged_as_positions_and_the_report_says_so(
    velocity_dataset, capsys
):
    report = _audit_json(str(velocity_dataset), capsys=capsys)
    assert _hold_still_flagged(report) == N_EPISODES  # every hold-still is a "zeroed block"
    (note,) = [w for w in report["dataset"]["warnings"] if "--control" in w]
    assert note.startswith(f"{N_EPISODES} of {N_EPISODES} episodes")


@pytest.mark.parametrize("control", ["delta", "velocity"])
def test_control_option_makes_holding_still_no_fault(velocity_dataset, control, capsys):
    report = _audit_json(str(velocity_dataset), "--control", control, capsys=capsys)
    assert _hold_still_flagged(report) == 0
    assert not [w for w in report["dataset"]["warnings"] if "--control" in w]
    streamed = _audit_json(
        str(velocity_dataset), "--control", control, "--max-memory", "1GB", capsys=capsys
    )
    assert [e["verdict"] for e in streamed["episodes"]] == [
        e["verdict"] for e in report["episodes"]
    ]


def test_control_position_keeps_the_position_verdicts(velocity_dataset, capsys):
    undeclared = _audit_json(str(velocity_dataset), capsys=capsys)
    declared = _audit_json(str(velocity_dataset), "--control", "position", capsys=capsys)
    assert declared["episodes"] == undeclared["episodes"]
    assert not [w for w in declared["dataset"]["warnings"] if "--control" in w]  # declared


def test_load_dataset_sets_and_checks_the_control(velocity_dataset):
    assert load_dataset(velocity_dataset).source.control is None
    assert load_dataset(velocity_dataset, control="delta").source.control == "delta"
    with pytest.raises(OptionError, match="control must be one of position, delta, velocity"):
        load_dataset(velocity_dataset, control="torque")


def test_an_unknown_control_is_a_usage_error(velocity_dataset, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["audit", str(velocity_dataset), "--control", "torque"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'torque'" in capsys.readouterr().err


def _records(out: str) -> list[dict]:
    """The per-episode records of ``watch --json`` (not its summary)."""
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return [r for r in lines if "content_hash" in r]


def test_watch_takes_the_control_too(velocity_dataset, capsys):
    assert main(["watch", str(velocity_dataset), "--once", "--json"]) == 0
    plain = _records(capsys.readouterr().out)
    assert main(["watch", str(velocity_dataset), "--once", "--json", "--control", "delta"]) == 0
    held = _records(capsys.readouterr().out)
    assert len(plain) == len(held) == N_EPISODES
    assert sum(r["verdict"] == "FAIL" for r in plain) > 0
    assert all(r["verdict"] != "FAIL" for r in held)


def _episodes(n_flagged: int, n_total: int, kind: str = "zeroed_block") -> list[EpisodeResult]:
    def flags(i: int) -> tuple[Flag, ...]:
        return (Flag(kind, i, "FAIL", 0.2, 0.1, "faults.zeroed_rate", ""),) if i < n_flagged else ()

    return [
        EpisodeResult(i, 10, "FAIL" if i < n_flagged else "PASS", flags(i)) for i in range(n_total)
    ]


def test_the_hint_needs_an_undeclared_control_and_one_flagged_episode_in_ten():
    assert CONTROL_HINT_SHARE == 0.1
    assert control_warnings(None, _episodes(1, 10))  # one in ten
    assert not control_warnings(None, _episodes(1, 11))  # fewer: a fault of a few episodes
    assert not control_warnings("position", _episodes(10, 10))  # declared: no assumption
    assert not control_warnings(None, _episodes(5, 10, kind="jerk_spikes"))  # other flags
    assert not control_warnings(None, [])


def test_with_control_leaves_the_data_alone():
    batch = batch_from_episodes([_velocity_episode(0)])
    moved = with_control(batch, "velocity")
    assert moved.source.control == "velocity" and batch.source.control is None
    assert moved.action is batch.action
    assert with_control(batch, None) is batch
    assert audit_batch(moved).episodes[0].verdict != "FAIL"


def test_a_steady_velocity_is_motion_and_a_zero_one_is_idle():
    from calibra_engine.audit.episode_metrics import compute_episode_metrics

    t = np.linspace(0.0, 1.0, 60)
    cruise = np.full((45, 4), 0.8)  # drives at a steady commanded velocity first
    parked = np.zeros((45, 4))  # holds still first
    episodes = []
    for seed in range(N_EPISODES):
        push = np.sin(np.pi * t)[:, None] * np.random.default_rng(seed).uniform(0.5, 1.5, (1, 4))
        episodes.append(np.concatenate([cruise if seed % 2 else parked, push]))
    velocity = with_control(batch_from_episodes(episodes), "velocity")
    idle_start = compute_episode_metrics(velocity).values["idle_start_s"]
    assert (idle_start[1::2] == 0).all()  # a steady command moves the robot: not idle
    assert (idle_start[0::2] >= 1.0).all()  # 45 zero commands at 30 Hz: 1.5 s still
    as_positions = compute_episode_metrics(batch_from_episodes(episodes)).values
    assert (as_positions["idle_start_s"][1::2] >= 1.0).all()  # a held position target is still
