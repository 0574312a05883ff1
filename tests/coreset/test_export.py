"""Coreset outputs: list files, the LeRobot command, and filtered dataset copies that reload exactly."""

from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from calibra_engine.coreset.export import (
    coreset_csv,
    coreset_document,
    export_filtered_dataset,
    lerobot_delete_command,
    write_coreset_list,
)
from calibra_engine.coreset.plan import Selection, plan_coreset
from calibra_engine.errors import OptionError
from calibra_engine.formats.detect import load_dataset
from tests.coreset.rerun_lerobot import episode_actions, rerun_actions
from tests.coreset.test_plan import clean_report
from tests.formats.hdf5_fixtures import write_robomimic_hdf5
from tests.formats.lerobot_fixtures import write_lerobot_v3, write_lerobot_v21


def episodes(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(int(rng.integers(5, 9)), 3)).astype(np.float32) for _ in range(n)]


def selection(*positions: int) -> Selection:
    empty = np.zeros(0, dtype=np.int64)
    return Selection(np.array(positions, np.int64), empty, {}, np.zeros(0), empty, len(positions))


def tree_digest(root) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def assert_same_episodes(exported, batch, positions):
    expected = batch.select(np.sort(positions))
    np.testing.assert_array_equal(exported.action, expected.action)
    np.testing.assert_array_equal(exported.state, expected.state)
    np.testing.assert_array_equal(exported.timestamp_s, expected.timestamp_s)
    np.testing.assert_array_equal(exported.lengths, expected.lengths)


@pytest.fixture
def v21(tmp_path):
    actions = episodes(5)
    root = write_lerobot_v21(tmp_path / "src21", actions, [a[:, :2] for a in actions])
    stats = {"action": {"min": [0, 0, 0], "max": [0, 0, 0], "mean": [0, 0, 0], "std": [0, 0, 0]}}
    stats["observation.images.cam"] = {"mean": [[[0.5]]]}
    (root / "meta/stats.json").write_text(json.dumps(stats))
    lines = [
        {"episode_index": e, "stats": {"index": {"min": [0], "max": [0], "count": [1]}}}
        for e in range(5)
    ]
    (root / "meta/episodes_stats.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    info = json.loads((root / "meta/info.json").read_text())
    info["features"]["observation.images.cam"] = {"dtype": "video", "shape": [8, 8, 3]}
    info["video_path"] = (
        "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    )
    info["total_videos"] = 5
    (root / "meta/info.json").write_text(json.dumps(info))
    video = root / "videos/chunk-000/observation.images.cam/episode_000003.mp4"
    video.parent.mkdir(parents=True)
    video.write_bytes(b"fake mp4 of episode 3")
    return root


def test_v21_export_reloads_exactly_with_consistent_meta(v21, tmp_path):
    batch = load_dataset(v21)
    before = tree_digest(v21)
    out = export_filtered_dataset(v21, batch, selection(3, 1), tmp_path / "out")
    assert tree_digest(v21) == before  # the input is never touched
    exported = load_dataset(out)
    assert_same_episodes(exported, batch, [1, 3])
    assert exported.episode_index.tolist() == [0, 1] and exported.warnings == ()
    info = json.loads((out / "meta/info.json").read_text())
    n_steps = int(batch.lengths[[1, 3]].sum())
    assert (info["total_episodes"], info["total_frames"], info["total_videos"]) == (2, n_steps, 2)
    assert info["splits"] == {"train": "0:2"}
    # episode 3 became episode 1: its video moved with it, bytes unchanged
    moved = out / "videos/chunk-000/observation.images.cam/episode_000001.mp4"
    assert moved.read_bytes() == b"fake mp4 of episode 3"
    assert not (out / "videos/chunk-000/observation.images.cam/episode_000000.mp4").exists()
    index = pq.read_table(out / "data/chunk-000/episode_000001.parquet").column("index")
    assert index.to_pylist() == list(range(int(batch.lengths[1]), n_steps))
    lines = [json.loads(x) for x in (out / "meta/episodes_stats.jsonl").read_text().splitlines()]
    assert [x["episode_index"] for x in lines] == [0, 1]
    assert lines[1]["stats"]["index"] == {
        "min": [batch.lengths[1]],
        "max": [n_steps - 1],
        "count": [batch.lengths[3]],
    }
    stats = json.loads((out / "meta/stats.json").read_text())
    kept = exported.action.astype(np.float64)
    np.testing.assert_allclose(stats["action"]["min"], kept.min(axis=0))
    np.testing.assert_allclose(stats["action"]["std"], kept.std(axis=0))
    assert stats["observation.images.cam"] == {"mean": [[[0.5]]]}  # not recomputable: kept
    note = json.loads((out / "calibra_export.json").read_text())
    assert note["source_episode_index"] == [1, 3] and note["n_video_files"] == 1


def test_v30_export_reloads_exactly_and_reindexes_episodes(tmp_path):
    actions = episodes(6, seed=1)
    src = write_lerobot_v3(
        tmp_path / "src30",
        actions,
        [a[:, :2] for a in actions],
        episodes_per_file=4,
        shuffle_seed=0,
    )
    batch = load_dataset(src)
    out = export_filtered_dataset(src, batch, selection(5, 0, 4), tmp_path / "out")
    exported = load_dataset(out)
    assert_same_episodes(exported, batch, [0, 4, 5])
    meta = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    lengths = batch.lengths[[0, 4, 5]]
    assert meta["episode_index"] == [0, 1, 2]
    assert meta["length"] == lengths.tolist()
    assert meta["dataset_to_index"] == np.cumsum(lengths).tolist()
    assert meta["data/file_index"] == [0, 0, 0]
    info = json.loads((out / "meta/info.json").read_text())
    assert (info["total_episodes"], info["total_frames"]) == (3, int(lengths.sum()))


def test_exports_load_with_rerun_lerobot_reader(v21, tmp_path):
    from rerun.experimental import LeRobotReader

    batch = load_dataset(v21)
    out = export_filtered_dataset(v21, batch, selection(4, 2), tmp_path / "out21")
    reader = LeRobotReader(out)
    assert (reader.version, reader.episodes()) == ("v2", [0, 1])
    exported = load_dataset(out)
    np.testing.assert_array_equal(rerun_actions(reader, 1), episode_actions(exported, 1))
    actions = episodes(4, seed=2)
    src = write_lerobot_v3(tmp_path / "src30", actions, [a[:, :2] for a in actions])
    out = export_filtered_dataset(src, load_dataset(src), selection(3, 1), tmp_path / "out30")
    reader = LeRobotReader(out)
    assert (reader.version, reader.episodes()) == ("v3", [0, 1])
    exported = load_dataset(out)
    np.testing.assert_array_equal(rerun_actions(reader, 0), episode_actions(exported, 0))


def test_hdf5_export_copies_kept_demos_with_attributes(tmp_path):
    src = tmp_path / "demo.hdf5"
    write_robomimic_hdf5(src)  # demos 1, 2, 10
    with h5py.File(src, "a") as h5:
        h5["data/demo_10"].attrs["operator"] = "alice"
        h5.create_group("mask").create_dataset("train", data=np.array([b"demo_1", b"demo_10"]))
    batch = load_dataset(src)
    positions = [int(np.flatnonzero(batch.episode_index == e)[0]) for e in (10, 1)]
    out = export_filtered_dataset(src, batch, selection(*positions), tmp_path / "out")
    exported = load_dataset(out)
    assert exported.episode_index.tolist() == [1, 10]
    assert_same_episodes(exported, batch, positions)
    with h5py.File(out / "demo.hdf5") as h5:
        assert sorted(h5["data"]) == ["demo_1", "demo_10"]
        assert h5["data/demo_10"].attrs["operator"] == "alice"
        assert h5["data"].attrs["env_args"] == h5py.File(src)["data"].attrs["env_args"]
        assert h5["mask/train"][()].tolist() == [b"demo_1", b"demo_10"]


def test_export_refuses_non_empty_dir_and_overlap_but_force_replaces(v21, tmp_path):
    batch = load_dataset(v21)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(OptionError, match="not empty; pass --force"):
        export_filtered_dataset(v21, batch, selection(0), out)
    assert (out / "keep.txt").exists()
    export_filtered_dataset(v21, batch, selection(0), out, force=True)
    assert not (out / "keep.txt").exists() and load_dataset(out).n_episodes == 1
    with pytest.raises(OptionError, match="overlaps the input"):
        export_filtered_dataset(v21, batch, selection(0), v21 / "inside", force=True)
    with pytest.raises(OptionError, match="overlaps the input"):
        export_filtered_dataset(v21, batch, selection(0), tmp_path, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "src21"]  # no staging left


def test_export_of_unsupported_format_is_a_clear_error(tmp_path):
    from dataclasses import replace

    from calibra_engine.batch import DatasetSource
    from tests.coreset.test_features import wavy_batch

    path = tmp_path / "a.mcap"
    path.write_bytes(b"not read")
    batch = replace(wavy_batch(n_episodes=2), source=DatasetSource("mcap", str(path)))
    with pytest.raises(OptionError, match="this dataset is mcap"):
        export_filtered_dataset(path, batch, selection(0), tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]  # nothing left behind


def test_lerobot_delete_command_golden():
    assert lerobot_delete_command("/data/pusht", [5, 0, 2]) == (
        "lerobot-edit-dataset --repo_id pusht --root /data/pusht --new_repo_id pusht_calibra "
        "--operation.type delete_episodes --operation.episode_indices '[0, 2, 5]'"
    )


def test_coreset_list_json_and_csv(tmp_path):
    from tests.coreset.test_features import wavy_batch

    batch = wavy_batch(n_episodes=6)
    plan = plan_coreset(batch, clean_report(6, p1="FAIL"), strategy="calibra")
    sel = plan.selection(2)
    path = write_coreset_list(plan, sel, tmp_path / "c.json", dataset_path="/d/set", keep=2)
    document = json.loads(path.read_text())
    assert document == coreset_document(plan, sel, dataset_path="/d/set", keep=2)
    assert document["selected"] == plan.order[:2].tolist()
    assert (document["strategy"], document["keep"], document["seed"]) == ("calibra", 2, None)
    by_episode = {r["episode_index"]: r for r in document["rejected"]}
    assert by_episode[1] == {
        "episode_index": 1,
        "reason": "filtered",
        "detail": "FAIL: frozen_block (faults.frozen_rate)",
    }
    assert len(by_episode) == 4
    not_selected = [r for r in document["rejected"] if r["reason"] == "not_selected"]
    assert all(r["nearest_selected_episode"] in document["selected"] for r in not_selected)
    rows = coreset_csv(plan, sel).splitlines()
    assert rows[0].startswith("episode_index,status,rank,reason")
    assert rows[2] == "1,filtered,,FAIL: frozen_block (faults.frozen_rate),,"
    assert sum(",selected," in r for r in rows) == 2
    write_coreset_list(plan, sel, tmp_path / "c.csv", dataset_path="/d/set")
    assert (tmp_path / "c.csv").read_text() == coreset_csv(plan, sel)
    with pytest.raises(OptionError, match=r"\.json or \.csv; found 'c\.txt'"):
        write_coreset_list(plan, sel, tmp_path / "c.txt", dataset_path="/d/set")
