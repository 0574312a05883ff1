"""Format detection by names on disk, and load_dataset dispatch."""

from __future__ import annotations

import os
import pickle
import sys
import time
import types

import numpy as np
import pytest

from calibra_engine.errors import DatasetError, FormatNotRecognizedError, OptionError
from calibra_engine.formats.detect import detect_format, load_dataset
from tests.formats.lerobot_fixtures import write_lerobot_v3, write_lerobot_v21

ACTIONS = [np.arange(12, dtype=np.float32).reshape(4, 3), np.ones((2, 3), np.float32)]


def touch(path, content: bytes = b"not a real file") -> None:
    """Detection reads names only, so placeholder bytes are enough."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content)


class _Marker:
    """Unpickling this creates a marker directory: proof that something loaded the pickle."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.mark.parametrize(
    ("layout", "expected"),
    [
        (["demo.hdf5"], "hdf5"),
        (["a.h5", "b.h5", "README.md"], "hdf5"),
        (["run_000.mcap", "run_001.mcap"], "mcap"),
        (["test_recordings/success/trajectory_1.mcap"], "mcap"),  # franka_teach_mcap, 3 deep
        (
            [
                "1.0.0/dataset_info.json",
                "1.0.0/features.json",
                "1.0.0/ds-train.tfrecord-00000-of-00002",
            ],
            "rlds",
        ),
        (["ds-train.tfrecord"], "rlds"),
        (["top.mcap", "nested/deeper.hdf5"], "mcap"),  # the shallowest data files win
    ],
)
def test_directory_layouts(tmp_path, layout, expected):
    for name in layout:
        touch(tmp_path / "ds" / name)
    assert detect_format(tmp_path / "ds") == expected


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("demo.hdf5", "hdf5"),
        ("demo.H5", "hdf5"),
        ("log.mcap", "mcap"),
        ("x.tfrecord-00000-of-00001", "rlds"),
    ],
)
def test_single_files(tmp_path, name, expected):
    touch(tmp_path / name)
    assert detect_format(tmp_path / name) == expected


def test_lerobot_v21_and_v3(tmp_path):
    assert detect_format(write_lerobot_v21(tmp_path / "a", ACTIONS)) == "lerobot"
    assert detect_format(write_lerobot_v3(tmp_path / "b", ACTIONS)) == "lerobot"


def test_parquet_without_info_json_says_info_json_missing(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", ACTIONS)
    (root / "meta" / "info.json").unlink()
    with pytest.raises(FormatNotRecognizedError, match=r"meta/info.json is missing"):
        detect_format(root)


def test_nested_lerobot_root_is_suggested(tmp_path):
    write_lerobot_v21(tmp_path / "cloth" / "dataset", ACTIONS)
    with pytest.raises(FormatNotRecognizedError, match=r"dataset/ holds meta/info.json"):
        detect_format(tmp_path / "cloth")


def test_unknown_layout_lists_what_was_found(tmp_path):
    touch(tmp_path / "ds" / "notes.txt")
    touch(tmp_path / "ds" / "tables" / "a.csv")
    touch(tmp_path / "ds" / "tables" / "b.csv")
    with pytest.raises(
        FormatNotRecognizedError,
        match=r"Found top-level entries \['notes.txt', 'tables/'\]; .*: 2 \.csv, 1 \.txt",
    ):
        detect_format(tmp_path / "ds")


def test_unknown_single_file(tmp_path):
    touch(tmp_path / "data.bin")
    with pytest.raises(FormatNotRecognizedError, match=r"found suffix '\.bin'"):
        detect_format(tmp_path / "data.bin")


def test_mixed_formats_at_one_level(tmp_path):
    touch(tmp_path / "ds" / "a.hdf5")
    touch(tmp_path / "ds" / "b.mcap")
    with pytest.raises(FormatNotRecognizedError, match=r"mixes formats \(hdf5, mcap\)"):
        detect_format(tmp_path / "ds")


def test_pickles_are_never_loaded(tmp_path):
    marker = tmp_path / "unpickled.marker"
    payload = pickle.dumps(_Marker(str(marker)))
    touch(tmp_path / "ds" / "demos.pkl", payload)
    touch(tmp_path / "ds" / "more.pickle", payload)
    # sanity: the payload really does write the marker when unpickled (in a scratch path)
    pickle.loads(pickle.dumps(_Marker(str(tmp_path / "scratch.marker"))))
    assert (tmp_path / "scratch.marker").exists()
    with pytest.raises(FormatNotRecognizedError, match=r"2 pickle files .* never loads pickles"):
        detect_format(tmp_path / "ds")
    with pytest.raises(FormatNotRecognizedError, match=r"never loads pickles"):
        load_dataset(tmp_path / "ds")
    with pytest.raises(FormatNotRecognizedError, match=r"demos.pkl is a pickle"):
        detect_format(tmp_path / "ds" / "demos.pkl")
    assert not marker.exists()


def test_non_existent_path(tmp_path):
    with pytest.raises(DatasetError, match=r"no such file or directory: .*missing_ds"):
        detect_format(tmp_path / "missing_ds")
    with pytest.raises(DatasetError, match=r"no such file or directory"):
        load_dataset(tmp_path / "missing_ds", format="hdf5")


def test_symlink_loop_to_parent(tmp_path):
    touch(tmp_path / "ds" / "sub" / "notes.txt")
    os.symlink(tmp_path / "ds", tmp_path / "ds" / "sub" / "up")
    started = time.perf_counter()
    with pytest.raises(DatasetError, match=r"symlink loop: sub/up points back to \."):
        detect_format(tmp_path / "ds")
    assert time.perf_counter() - started < 5.0


def test_self_referencing_symlink(tmp_path):
    os.symlink(tmp_path / "self", tmp_path / "self")
    with pytest.raises(DatasetError, match=r"symlink loop: .*self points back to itself"):
        detect_format(tmp_path / "self")


def test_load_dataset_dispatches_to_lerobot(tmp_path):
    root = write_lerobot_v3(tmp_path / "ds", ACTIONS, [a + 1 for a in ACTIONS])
    calls = []
    batch = load_dataset(root, progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_array_equal(batch.action, np.concatenate(ACTIONS))
    assert (batch.source.format, calls) == ("lerobot", [(1, 1)])
    explicit = load_dataset(root, format="lerobot", action_key="observation.state")
    np.testing.assert_array_equal(explicit.action, np.concatenate(ACTIONS) + 1)


def test_load_dataset_dispatches_lazily_to_other_adapters(tmp_path, monkeypatch):
    received = []
    fake = types.ModuleType("calibra_engine.formats.hdf5")
    fake.load_hdf5 = lambda path, **options: received.append((path, options)) or "batch"
    monkeypatch.setitem(sys.modules, "calibra_engine.formats.hdf5", fake)
    touch(tmp_path / "demo.hdf5")
    progress = print
    assert load_dataset(tmp_path / "demo.hdf5", action_key="joint", progress=progress) == "batch"
    assert received == [
        (tmp_path / "demo.hdf5", {"action_key": "joint", "state_key": None, "progress": print})
    ]


def test_load_dataset_unknown_format_name(tmp_path):
    with pytest.raises(OptionError, match=r"format must be 'auto' or one of .*found 'parquet'"):
        load_dataset(tmp_path, format="parquet")
