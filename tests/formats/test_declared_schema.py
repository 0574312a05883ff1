"""info.json declarations that disagree with the data are dataset warnings (report and terminal)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.formats.lerobot.read import load_lerobot
from tests.formats.lerobot_fixtures import write_lerobot_v3

RNG = np.random.default_rng(0)
ACTIONS = [np.cumsum(RNG.normal(0, 0.01, (40, 6)), axis=0) for _ in range(4)]


def _features(shape, dtype="float32"):
    return {
        "action": {"dtype": dtype, "shape": shape, "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def test_agreeing_metadata_gives_no_warning(tmp_path):
    assert load_lerobot(write_lerobot_v3(tmp_path / "ds", ACTIONS)).warnings == ()


def test_a_declared_shape_over_other_data_is_a_warning(tmp_path, capsys):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, info_overrides={"features": _features([99])})
    expected = (
        "info.json declares features['action'] shape [99]; the data has 6 values per step "
        "(using the data)"
    )
    batch = load_lerobot(root)
    assert batch.warnings == (expected,)
    assert batch.action.shape == (160, 6)  # the files are the truth
    out = tmp_path / "report.json"
    assert main(["audit", str(root), "--out", str(out)]) == 0
    assert expected in " ".join(capsys.readouterr().out.split())
    warnings = json.loads(out.read_text())["dataset"]["warnings"]
    assert len(warnings) == 2 and warnings[0] == expected
    assert warnings[1].startswith("4 episodes: ")  # the fixture is a 4-episode dataset


def test_a_declared_dtype_over_other_data_is_a_warning(tmp_path):
    root = write_lerobot_v3(
        tmp_path / "ds", ACTIONS, info_overrides={"features": _features([6], "int64")}
    )
    assert load_lerobot(root).warnings == (
        "info.json declares features['action'] dtype 'int64'; the data stores float32 "
        "(using the data)",
    )


def test_a_declared_fps_the_timestamps_contradict_is_a_warning(tmp_path):
    stamps = [np.arange(40, dtype=np.float32) / 15 for _ in ACTIONS]  # recorded at 15 Hz
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, fps=30, timestamps=stamps)
    assert load_lerobot(root).warnings == (
        "info.json declares fps 30; the timestamps step at a median 0.06667 s (15 Hz)",
    )


@pytest.mark.parametrize(("factor", "unit"), [(1e3, "milliseconds"), (1e6, "microseconds")])
def test_timestamps_in_a_smaller_time_unit_are_named(tmp_path, factor, unit):
    stamps = [np.arange(40) * factor / 30 for _ in ACTIONS]  # 30 Hz, written in ms or µs
    root = write_lerobot_v3(
        tmp_path / "ds", ACTIONS, fps=30, timestamps=stamps, timestamp_dtype=np.float64
    )
    (warning,) = load_lerobot(root).warnings
    assert warning.endswith(
        f"Hz): timestamps in {unit}? LeRobot stores seconds (each step reads as a gap)"
    )


def test_a_clock_within_one_percent_of_the_declared_fps_is_not_a_disagreement(tmp_path):
    stamps = [np.arange(40) / 29.97 for _ in ACTIONS]  # NTSC: 0.1% slow
    root = write_lerobot_v3(
        tmp_path / "ds", ACTIONS, fps=30, timestamps=stamps, timestamp_dtype=np.float64
    )
    assert load_lerobot(root).warnings == ()


def test_the_streamed_audit_reports_the_same_warnings(tmp_path):
    from calibra_engine.audit import audit_batch
    from calibra_engine.audit.streaming import audit_streaming, open_source

    stamps = [np.arange(40, dtype=np.float32) / 15 for _ in ACTIONS]
    root = write_lerobot_v3(
        tmp_path / "ds",
        ACTIONS,
        fps=30,
        timestamps=stamps,
        episodes_per_file=2,
        info_overrides={"features": _features([99])},
    )
    whole = audit_batch(load_lerobot(root), n_resamples=10)
    streamed = audit_streaming(open_source(root), n_resamples=10, max_chunk_steps=80)
    assert streamed.dataset["streaming"]["n_chunks"] == 2
    assert len(whole.dataset["warnings"]) == 3  # shape, fps and only 4 episodes
    assert streamed.dataset["warnings"] == whole.dataset["warnings"]
