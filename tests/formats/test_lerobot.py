"""LeRobot v2.1 / v3.0 adapter on synthetic datasets written in the real layouts."""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.detect import detect_format
from calibra_engine.formats.lerobot.read import load_lerobot
from tests.formats.lerobot_fixtures import write_lerobot_v3, write_lerobot_v21


def ramp(n_steps: int, n_dims: int, start: float) -> np.ndarray:
    """Row t, column d = start + t + d / 10 (distinct, exactly representable in float32)."""
    return (start + np.arange(n_steps)[:, None] + np.arange(n_dims)[None, :] / 10).astype(
        np.float32
    )


LENGTHS = (5, 3, 4)
ACTIONS = [ramp(n, 7, 100.0 * e) for e, n in enumerate(LENGTHS)]
STATES = [ramp(n, 9, -100.0 * e) for e, n in enumerate(LENGTHS)]


def tree_hash(root) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# -- round trips ---------------------------------------------------------------------------------


def test_v3_round_trip_single_file(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, STATES, fps=30, task_indices=[0, 1, 1])
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.offsets, [0, 5, 8, 12])  # cumsum of 5, 3, 4
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    np.testing.assert_array_equal(batch.state, np.concatenate(STATES))
    np.testing.assert_array_equal(batch.episode_index, [0, 1, 2])
    np.testing.assert_array_equal(batch.task_index, [0, 1, 1])
    # timestamp = frame_index / 30 stored as float32, widened to float64
    expected_s = np.concatenate([(np.arange(n) / 30).astype(np.float32) for n in LENGTHS])
    np.testing.assert_array_equal(batch.timestamp_s, expected_s.astype(np.float64))
    assert batch.timestamp_s.dtype == np.float64
    assert batch.fps_hz == 30.0
    assert batch.timestamps_synthesized is False
    assert batch.action_names == tuple(f"a{i}" for i in range(7))
    assert batch.state_names == tuple(f"s{i}" for i in range(9))
    assert (batch.source.format, batch.source.version) == ("lerobot", "v3.0")
    assert batch.warnings == ()
    assert detect_format(root) == "lerobot"


def test_v21_round_trip_list_double_columns(tmp_path):
    # so101_bimanual_cloth stores list<double> columns and float64 timestamps
    root = write_lerobot_v21(
        tmp_path / "ds", ACTIONS, STATES, fps=20, value_type="list", timestamp_dtype=np.float64
    )
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.offsets, [0, 5, 8, 12])
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    assert batch.action.dtype == np.float32
    np.testing.assert_array_equal(batch.timestamp_s[5:8], np.arange(3) / 20)  # exact in float64
    assert batch.fps_hz == 20.0
    assert batch.source.version == "v2.1"
    # as in so101_bimanual_cloth, info.json says float32 over list<double> data: a warning
    assert batch.warnings == (
        "info.json declares features['action'] dtype 'float32'; the data stores float64 "
        "(using the data)",
        "info.json declares features['observation.state'] dtype 'float32'; the data stores "
        "float64 (using the data)",
    )


def test_v3_many_files_gapped_episode_indices(tmp_path):
    root = write_lerobot_v3(
        tmp_path / "ds", ACTIONS, STATES, episode_indices=[0, 2, 5], episodes_per_file=2
    )
    assert len(list((root / "data" / "chunk-000").glob("file-*.parquet"))) == 2
    calls = []
    batch = load_lerobot(root, progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_array_equal(batch.episode_index, [0, 2, 5])
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    assert calls == [(1, 2), (2, 2)]
    assert batch.warnings == ()


def test_v21_episodes_sorted_numerically_across_chunks(tmp_path):
    # chunks_size=2 puts episodes 0,1 in chunk-000, 2,3 in chunk-001, 10 in chunk-005
    actions = [ramp(2, 3, 10.0 * e) for e in range(5)]
    root = write_lerobot_v21(
        tmp_path / "ds", actions, episode_indices=[10, 0, 3, 1, 2], chunks_size=2
    )
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.episode_index, [0, 1, 2, 3, 10])
    np.testing.assert_array_equal(batch.action[:2], actions[1])  # episode 0 was written second
    assert batch.state is None
    assert batch.state_names == ()


def test_v3_shuffled_rows_are_sorted_by_episode_then_frame(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, STATES, shuffle_seed=7)
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.offsets, [0, 5, 8, 12])
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    np.testing.assert_array_equal(batch.state, np.concatenate(STATES))
    assert batch.warnings == ("rows were not in (episode_index, frame_index) order; sorted them",)


@given(
    lengths=st.lists(st.integers(1, 9), min_size=1, max_size=8),
    n_dims=st.integers(1, 4),
    per_file=st.integers(1, 8),
    shuffle=st.booleans(),
)
def test_v3_load_matches_written_episodes(tmp_path_factory, lengths, n_dims, per_file, shuffle):
    root = tmp_path_factory.mktemp("ds")
    actions = [ramp(n, n_dims, 50.0 * e) for e, n in enumerate(lengths)]
    write_lerobot_v3(root, actions, episodes_per_file=per_file, shuffle_seed=1 if shuffle else None)
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.lengths, lengths)
    np.testing.assert_array_equal(batch.action, np.concatenate(actions))


# -- keys, names, gripper, timestamps -------------------------------------------------------------


def test_alternative_keys_and_overrides(tmp_path):
    root = write_lerobot_v21(
        tmp_path / "ds", ACTIONS, STATES, action_key="actions", state_key="state"
    )
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    np.testing.assert_array_equal(batch.state, np.concatenate(STATES))
    # override: use the state column as the action, and no such state key
    swapped = load_lerobot(root, action_key="state", state_key="actions")
    np.testing.assert_array_equal(swapped.action, np.concatenate(STATES))
    with pytest.raises(SchemaError, match=r"action_key 'act' not found.*'actions', 'state'"):
        load_lerobot(root, action_key="act")


def test_observation_states_key(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, STATES, state_key="observation.states")
    np.testing.assert_array_equal(load_lerobot(root).state, np.concatenate(STATES))


def test_nested_and_dict_names(tmp_path):
    nested = [[f"j{i}" for i in range(7)]]  # g1_inspire style [[...]]
    motors = {"motors": [f"m{i}" for i in range(9)]}
    root = write_lerobot_v3(
        tmp_path / "ds", ACTIONS, STATES, action_names=nested, state_names=motors
    )
    batch = load_lerobot(root)
    assert batch.action_names == tuple(f"j{i}" for i in range(7))
    assert batch.state_names == tuple(f"m{i}" for i in range(9))


def test_wrong_name_count_falls_back_with_warning(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, action_names=["x", "y"])
    batch = load_lerobot(root)
    assert batch.action_names == tuple(f"action_{i}" for i in range(7))
    assert batch.warnings == (
        "info.json features['action'] lists 2 names; the data has 7 values per step; "
        "using generated names",
    )


def test_gripper_extra_from_action_then_state(tmp_path):
    names = ["j0", "j1", "j2", "j3", "j4", "Gripper.pos", "j6"]
    root = write_lerobot_v3(tmp_path / "a", ACTIONS, STATES, action_names=names)
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.extras["gripper"], batch.action[:, 5:6])
    state_names = [f"s{i}" for i in range(8)] + ["gripper"]
    root = write_lerobot_v3(tmp_path / "s", ACTIONS, STATES, state_names=state_names)
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.extras["gripper"], batch.state[:, 8:9])
    assert "gripper" not in load_lerobot(write_lerobot_v3(tmp_path / "n", ACTIONS)).extras


def test_missing_timestamps_synthesized_from_frame_index(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS, fps=15, with_timestamp=False)
    batch = load_lerobot(root)
    assert batch.timestamps_synthesized is True
    np.testing.assert_array_equal(batch.timestamp_s[:5], np.arange(5) / 15)
    np.testing.assert_array_equal(batch.timestamp_s[5:8], np.arange(3) / 15)


def test_only_needed_columns_are_read(tmp_path, monkeypatch):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, image_key="observation.images.front")
    read_columns = []
    original = pq.ParquetFile.read

    def spy(self, *args, columns=None, **kwargs):
        read_columns.append(tuple(columns))
        return original(self, *args, columns=columns, **kwargs)

    monkeypatch.setattr(pq.ParquetFile, "read", spy)
    load_lerobot(root)
    data = ("action", "timestamp", "frame_index", "episode_index", "task_index")
    episode_meta = ("episode_index", "length")  # meta/episodes/*.parquet, for the cross-check
    assert sorted(read_columns) == sorted([data, episode_meta])


# -- metadata that disagrees with the files --------------------------------------------------------


def test_info_totals_disagree_warns(tmp_path):
    root = write_lerobot_v21(
        tmp_path / "ds", ACTIONS, info_overrides={"total_episodes": 105, "total_frames": 20}
    )
    batch = load_lerobot(root)
    assert batch.n_episodes == 3
    assert batch.warnings == (
        "info.json declares 105 episodes, 3 found",
        "info.json declares 20 frames, 12 found",
    )


def test_v21_episodes_jsonl_disagrees_warns(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    lines = [{"episode_index": 0, "length": 5}, {"episode_index": 1, "length": 9}]
    lines += [{"episode_index": 7, "length": 2}]
    (root / "meta" / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in lines))
    batch = load_lerobot(root)
    assert batch.warnings == (
        "meta/episodes.jsonl lists 3 episodes, 3 found in data/ (missing: 7)",
        "data/ holds episodes not listed in meta/episodes.jsonl: 2",
        "meta/episodes.jsonl lengths differ from the data for 1 episodes "
        "(episode 1: 9 declared, 3 found)",
    )


def test_v21_episodes_jsonl_same_episodes_other_lengths_warns(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    lengths = load_lerobot(root).lengths.tolist()
    declared = [lengths[0], lengths[1] + 6, lengths[2] + 1]
    lines = [{"episode_index": i, "length": n} for i, n in enumerate(declared)]
    (root / "meta" / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in lines))
    assert load_lerobot(root).warnings == (
        "meta/episodes.jsonl lengths differ from the data for 2 episodes "
        f"(episode 1: {declared[1]} declared, {lengths[1]} found, "
        f"episode 2: {declared[2]} declared, {lengths[2]} found)",
    )


def test_v21_broken_episodes_jsonl_line_warns(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    (root / "meta" / "episodes.jsonl").write_text('{"episode_index": 0, "length": 5}\n{oops\n')
    (warning,) = load_lerobot(root).warnings
    assert warning.startswith(
        "meta/episodes.jsonl line 2 is not an episode record (JSONDecodeError"
    )


def test_v3_missing_data_file_warns_against_episode_index(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, episodes_per_file=1)
    (root / "data" / "chunk-000" / "file-001.parquet").unlink()  # episode 1 gone
    batch = load_lerobot(root)
    np.testing.assert_array_equal(batch.episode_index, [0, 2])
    assert batch.warnings == (
        "info.json declares 3 episodes, 2 found",
        "info.json declares 12 frames, 9 found",
        "meta/episodes/*.parquet lists 3 episodes, 2 found in data/ (missing: 1)",
    )


def test_extra_non_parquet_files_in_data_are_ignored(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    (root / "data" / "metadata").mkdir()
    (root / "data" / "metadata" / "episode_000000.json").write_text("{}")
    batch = load_lerobot(root)
    assert (batch.n_episodes, batch.warnings) == (3, ())


# -- values that are findings, not errors ------------------------------------------------------------


def test_nan_actions_and_non_monotonic_timestamps_load(tmp_path):
    actions = [a.copy() for a in ACTIONS]
    actions[1][1, 2] = np.nan
    stamps = [np.arange(n) / 30 for n in LENGTHS]
    stamps[2] = np.array([0.0, 0.1, 0.05, 0.2])  # the clock goes backwards once
    root = write_lerobot_v3(tmp_path / "ds", actions, timestamps=stamps)
    batch = load_lerobot(root)
    assert np.isnan(batch.action[6, 2])  # row 5 + 1
    assert np.isnan(batch.action).sum() == 1
    np.testing.assert_allclose(batch.timestamp_s[8:], [0.0, 0.1, 0.05, 0.2], atol=1e-7)


def test_loading_never_modifies_input(tmp_path):
    root = write_lerobot_v3(tmp_path / "v3", ACTIONS, STATES, shuffle_seed=3)
    root21 = write_lerobot_v21(tmp_path / "v21", ACTIONS, STATES)
    before = tree_hash(tmp_path)
    load_lerobot(root)
    load_lerobot(root21)
    assert tree_hash(tmp_path) == before


# -- bad input -----------------------------------------------------------------------------------------


def test_missing_info_json(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    (root / "meta" / "info.json").unlink()
    with pytest.raises(DatasetError, match=r"meta/info.json is missing.*'data/', 'meta/'"):
        load_lerobot(root)


def test_corrupt_info_json_names_file_and_line(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS)
    (root / "meta" / "info.json").write_text('{\n  "fps": 30,\n  "features": {oops}\n}')
    with pytest.raises(DatasetError, match=r"meta/info.json .* not valid JSON: .* at line 3 col"):
        load_lerobot(root)


def test_truncated_parquet_names_file(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    target = root / "data" / "chunk-000" / "episode_000001.parquet"
    target.write_bytes(target.read_bytes()[:-40])  # cut into the footer
    with pytest.raises(DatasetError, match=r"cannot read data/chunk-000/episode_000001\.parquet"):
        load_lerobot(root)


def test_empty_v21_episode_names_episode(tmp_path):
    actions = [ACTIONS[0], np.zeros((0, 7), np.float32), ACTIONS[2]]
    root = write_lerobot_v21(tmp_path / "ds", actions)
    with pytest.raises(EpisodeError, match=r"episode 1 in data/chunk-000/episode_000001\.parquet"):
        load_lerobot(root)


def test_action_width_differs_between_episodes(tmp_path):
    actions = [ACTIONS[0], ACTIONS[1], ramp(4, 6, 0.0)]
    root = write_lerobot_v21(tmp_path / "ds", actions)
    with pytest.raises(
        SchemaError,
        match=r"'action' with 7 values per step \(as in data/chunk-000/episode_000000\.parquet\); "
        r"found 6 in data/chunk-000/episode_000002\.parquet \(episode 2\)",
    ):
        load_lerobot(root)


def test_list_width_differs_within_a_file(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS)
    path = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    rows = [[1.0, 2.0]] * 6 + [[1.0]] + [[1.0, 2.0]] * 5  # row 6 belongs to episode 1
    table = table.set_column(0, "action", pa.array(rows, pa.list_(pa.float64())))
    pq.write_table(table, path)
    with pytest.raises(
        SchemaError,
        match=r"row 0 of data/chunk-000/file-000.parquet has 2 values, row 6 \(episode 1\) has 1",
    ):
        load_lerobot(root)


def test_no_action_column_lists_columns(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, action_key="joint_cmd")
    with pytest.raises(
        SchemaError, match=r"no action column.*found columns \['joint_cmd', 'timestamp'"
    ):
        load_lerobot(root)


def test_non_existent_path(tmp_path):
    with pytest.raises(DatasetError, match=r"no such file or directory: .*nowhere"):
        load_lerobot(tmp_path / "nowhere")


def test_file_instead_of_dataset_root(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS)
    with pytest.raises(DatasetError, match=r"expected a LeRobot dataset directory.*is a file"):
        load_lerobot(root / "meta" / "info.json")


def test_no_episode_files(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    for file in (root / "data" / "chunk-000").iterdir():
        file.rename(file.with_name(file.name.replace("episode_", "ep")))
    with pytest.raises(DatasetError, match=r"no episode parquet files.*found 3 other parquet"):
        load_lerobot(root)


def test_symlink_loop_in_data_raises_without_hanging(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    os.symlink(root / "data", root / "data" / "chunk-000" / "loop")
    started = time.perf_counter()
    with pytest.raises(
        DatasetError, match=r"symlink loop: data/chunk-000/loop points back to data"
    ):
        load_lerobot(root)
    assert time.perf_counter() - started < 5.0


# -- speed ----------------------------------------------------------------------------------------------


@pytest.mark.slow  # 1M steps written and read twice, with a timing budget: run with the full suite
def test_v3_million_steps_20k_episodes_adds_little_over_raw_read(tmp_path):
    # 1,000,000 steps x 7 dims in 20,000 episodes of 50 steps, one file (the real v3 layout)
    n_steps, n_episodes, n_dims = 1_000_000, 20_000, 7
    episodes = np.repeat(np.arange(n_episodes), n_steps // n_episodes)
    frames = np.tile(np.arange(n_steps // n_episodes), n_episodes)
    values = np.random.default_rng(0).standard_normal(n_steps * n_dims).astype(np.float32)
    table = pa.table(
        {
            "action": pa.FixedSizeListArray.from_arrays(pa.array(values), n_dims),
            "timestamp": pa.array((frames / 30).astype(np.float32)),
            "frame_index": pa.array(frames),
            "episode_index": pa.array(episodes),
            "task_index": pa.array(np.zeros(n_steps, dtype=np.int64)),
        }
    )
    root = write_lerobot_v3(tmp_path / "ds", [np.zeros((1, n_dims))])  # meta + layout
    data_file = root / "data" / "chunk-000" / "file-000.parquet"
    pq.write_table(table, data_file)
    (root / "meta" / "episodes").rename(tmp_path / "unused_meta")
    columns = ["action", "timestamp", "frame_index", "episode_index", "task_index"]

    def best_of_two(function) -> float:
        times = []
        for _ in range(2):
            started = time.perf_counter()
            function()
            times.append(time.perf_counter() - started)
        return min(times)

    raw_s = best_of_two(lambda: pq.read_table(data_file, columns=columns))
    loaded = []
    load_s = best_of_two(lambda: loaded.append(load_lerobot(root)))
    batch = loaded[-1]
    assert (batch.n_episodes, batch.n_steps) == (n_episodes, n_steps)
    # measured on a loaded 2-core machine: raw ~0.11 s, load ~0.16 s; 0.5 s leaves 10x margin
    assert load_s - raw_s < 0.5
