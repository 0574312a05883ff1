"""RLDS adapter: CRC32C, protobuf wire decoding, TFDS layout, mapping onto EpisodeBatch."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.errors import DatasetError, FormatNotRecognizedError, SchemaError
from calibra_engine.formats._tf_example import (
    BYTES,
    FLOAT,
    INT64,
    decode_floats,
    decode_int64s,
    parse_record,
)
from calibra_engine.formats._tfrecord import crc32c, crc32c_many, masked_crc32c
from calibra_engine.formats.rlds import is_rlds, load_rlds
from tests.formats.rlds_fixtures import (
    encode_example,
    encode_sequence_example,
    features_json,
    frame_records,
    write_rlds_dataset,
)

SHARD0 = "toy-train.tfrecord-00000-of-00002"
SHARD1 = "toy-train.tfrecord-00001-of-00002"


def _episode(seed: int, n_steps: int = 5, *, action_dims: int = 7) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "action": rng.normal(size=(n_steps, action_dims)).astype(np.float32),
        "observation/state": rng.normal(size=(n_steps, 3)).astype(np.float32),
        "observation/image": [b"\xff\xd8jpeg-%d" % i for i in range(n_steps)],
        "reward": np.zeros(n_steps, dtype=np.float32),
        "language_instruction": [b"pick the cube"] * n_steps,
        "episode_metadata/file_path": [b"/raw/episode_%d.h5" % seed],
    }


# ---- CRC32C --------------------------------------------------------------------------------
# RFC 3720 (iSCSI) appendix B.4 test vectors, plus the usual "123456789" check value.
CRC_VECTORS = [
    (bytes(32), 0x8A9136AA),
    (b"\xff" * 32, 0x62A8AB43),
    (bytes(range(32)), 0x46DD794E),
    (bytes(range(31, -1, -1)), 0x113FDB5C),
    (b"123456789", 0xE3069283),
    (b"", 0x00000000),
]


@pytest.mark.parametrize(("data", "expected"), CRC_VECTORS)
def test_crc32c_matches_published_vectors(data, expected):
    assert crc32c(data) == expected
    vectorized = crc32c_many(data + b"pad", np.array([0]), np.array([len(data)]))
    assert int(vectorized[0]) == expected


@given(
    st.binary(min_size=0, max_size=3000),
    st.lists(st.tuples(st.integers(0, 3000), st.integers(0, 1200)), min_size=1, max_size=8),
)
def test_vectorized_crc_equals_bytewise_reference(blob, ranges):
    starts = np.array([min(s, len(blob)) for s, _ in ranges], dtype=np.int64)
    lengths = np.array(
        [min(n, len(blob) - s) for s, (_, n) in zip(starts, ranges, strict=True)], np.int64
    )
    expected = [crc32c(blob[s : s + n]) for s, n in zip(starts, lengths, strict=True)]
    assert crc32c_many(blob, starts, lengths).tolist() == expected


def test_masked_crc_rotates_right_15_and_adds_delta():
    # masked(0) = 0 + 0xA282EAD8; masked(1 << 15) = (1) + 0xA282EAD8;
    # masked(1) = (1 << 17) + 0xA282EAD8 = 0xA284EAD8
    assert masked_crc32c(0) == 0xA282EAD8
    assert masked_crc32c(1 << 15) == 0xA282EAD9
    assert masked_crc32c(1) == 0xA284EAD8
    assert masked_crc32c(np.array([1], dtype=np.uint32)).tolist() == [0xA284EAD8]


# ---- protobuf wire format ------------------------------------------------------------------
def _protobuf_example_class():
    """tf.train.Example defined dynamically with the protobuf package (an independent encoder)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    field = descriptor_pb2.FieldDescriptorProto
    repeated, optional = field.LABEL_REPEATED, field.LABEL_OPTIONAL
    proto = descriptor_pb2.FileDescriptorProto(name="calibra_test_example.proto", package="t")
    for name, value_type in (
        ("BytesList", field.TYPE_BYTES),
        ("FloatList", field.TYPE_FLOAT),
        ("Int64List", field.TYPE_INT64),
    ):
        message = proto.message_type.add(name=name)
        message.field.add(name="value", number=1, type=value_type, label=repeated)
        if value_type != field.TYPE_BYTES:
            message.field[0].options.packed = True
    feature = proto.message_type.add(name="Feature")
    feature.oneof_decl.add(name="kind")
    for number, name in ((1, "bytes_list"), (2, "float_list"), (3, "int64_list")):
        list_type = ".t." + name.title().replace("_", "")
        feature.field.add(
            name=name, number=number, type=field.TYPE_MESSAGE, label=optional,
            type_name=list_type, oneof_index=0,
        )  # fmt: skip
    features = proto.message_type.add(name="Features")
    entry = features.nested_type.add(name="FeatureEntry")
    entry.options.map_entry = True
    entry.field.add(name="key", number=1, type=field.TYPE_STRING, label=optional)
    entry.field.add(
        name="value", number=2, type=field.TYPE_MESSAGE, label=optional, type_name=".t.Feature"
    )
    features.field.add(
        name="feature", number=1, type=field.TYPE_MESSAGE, label=repeated,
        type_name=".t.Features.FeatureEntry",
    )  # fmt: skip
    example = proto.message_type.add(name="Example")
    example.field.add(
        name="features", number=1, type=field.TYPE_MESSAGE, label=optional, type_name=".t.Features"
    )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("t.Example"))


INT_VALUES = [-(2**63), -1, 0, 1, 127, 128, 300, 2**40, 2**63 - 1]


def test_decoder_reads_examples_serialized_by_the_protobuf_library():
    example = _protobuf_example_class()()
    feature = example.features.feature
    feature["steps/action"].float_list.value.extend([1.5, -2.25, 3.0])
    feature["steps/is_first"].int64_list.value.extend(INT_VALUES)
    feature["steps/image"].bytes_list.value.extend([b"a", b"bc", b""])
    buf = example.SerializeToString()
    features, is_sequence = parse_record(buf)
    assert not is_sequence
    assert {k: f.kind for k, f in features.items()} == {
        "steps/action": FLOAT,
        "steps/is_first": INT64,
        "steps/image": BYTES,
    }
    assert decode_floats(buf, features["steps/action"]).tolist() == [1.5, -2.25, 3.0]
    assert decode_int64s(buf, features["steps/is_first"]).tolist() == INT_VALUES


def test_fixture_encoder_output_parses_with_the_protobuf_library():
    buf = encode_example(
        {"a": np.array([0.5, 4.0], dtype=np.float32), "b": np.array(INT_VALUES), "c": [b"xy"]}
    )
    example = _protobuf_example_class().FromString(buf)
    feature = example.features.feature
    assert list(feature["a"].float_list.value) == [0.5, 4.0]
    assert list(feature["b"].int64_list.value) == INT_VALUES
    assert list(feature["c"].bytes_list.value) == [b"xy"]


# ---- layout detection ----------------------------------------------------------------------
def test_is_rlds_accepts_dataset_and_version_dirs_only(tmp_path):
    version_dir = write_rlds_dataset(tmp_path, [_episode(0), _episode(1)])
    assert version_dir == tmp_path / "toy" / "1.0.0"
    assert is_rlds(version_dir)
    assert is_rlds(tmp_path / "toy")
    assert not is_rlds(tmp_path)  # two levels up: not an RLDS dir itself
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / SHARD0).write_bytes((version_dir / SHARD0).read_bytes())
    assert not is_rlds(bare)  # shards without dataset_info.json / features.json
    assert not is_rlds(tmp_path / "missing")


def test_parent_of_a_dataset_points_to_it(tmp_path):
    write_rlds_dataset(tmp_path, [_episode(0)])
    with pytest.raises(FormatNotRecognizedError, match=r"found: toy/; toy/ is an RLDS dataset"):
        load_rlds(tmp_path)


def test_directory_without_shards_is_not_recognized_and_lists_entries(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "features.json").write_text("{}")
    with pytest.raises(FormatNotRecognizedError, match=r"found: features\.json, notes\.txt"):
        load_rlds(tmp_path)


# ---- round trip ----------------------------------------------------------------------------
def test_round_trip_arrays_order_and_metadata(tmp_path):
    episodes = [_episode(seed, n_steps=4 + seed) for seed in range(5)]
    calls = []
    batch = load_rlds(
        write_rlds_dataset(tmp_path, episodes, n_shards=2),
        progress=lambda done, total: calls.append((done, total)),
    )
    # np.array_split(5 records, 2 shards) -> shard 0 holds episodes 0..2, shard 1 holds 3..4
    assert calls == [(1, 2), (2, 2)]
    assert batch.lengths.tolist() == [4, 5, 6, 7, 8]
    assert batch.episode_index.tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(batch.action, np.concatenate([e["action"] for e in episodes]))
    np.testing.assert_array_equal(
        batch.state, np.concatenate([e["observation/state"] for e in episodes])
    )
    assert batch.source.format == "rlds"
    assert batch.source.version == "1.0.0"
    assert batch.action_names == tuple(f"action_{i}" for i in range(7))


def test_episode_order_is_split_order_of_dataset_info_then_shard_number(tmp_path):
    # episode e has every action value equal to e; train gets 0..5 (3 shards), test 6..9
    episodes = [{"action": np.full((3, 2), e, dtype=np.float32)} for e in range(10)]
    write_rlds_dataset(tmp_path, episodes[:6], n_shards=3, split="train")
    path = write_rlds_dataset(tmp_path, episodes[6:], n_shards=2, split="test")
    info = json.loads((path / "dataset_info.json").read_text())
    info["splits"] = [{"name": "train", "shardLengths": ["2"] * 3}, *info["splits"]]
    (path / "dataset_info.json").write_text(json.dumps(info))
    batch = load_rlds(path)
    # by file name, "toy-test..." would sort before "toy-train..."
    assert batch.action[batch.offsets[:-1], 0].tolist() == list(range(10))
    assert batch.episode_index.tolist() == list(range(10))


def test_missing_timestamps_are_synthesized_at_10_hz_with_a_warning(tmp_path):
    batch = load_rlds(write_rlds_dataset(tmp_path, [_episode(0, n_steps=4)]))
    assert batch.timestamps_synthesized
    assert batch.fps_hz is None
    np.testing.assert_allclose(batch.timestamp_s, [0.0, 0.1, 0.2, 0.3])
    assert any("synthesized at 10 Hz" in w for w in batch.warnings)


def test_declared_control_frequency_drives_synthesized_timestamps(tmp_path):
    path = write_rlds_dataset(
        tmp_path, [_episode(0, n_steps=3)], n_shards=1, info_extra={"control_frequency_hz": 20}
    )
    batch = load_rlds(path)
    assert batch.fps_hz == 20.0
    np.testing.assert_allclose(batch.timestamp_s, [0.0, 0.05, 0.10])  # k / 20 Hz


def test_recorded_timestamps_are_used(tmp_path):
    episode = _episode(0, n_steps=3)
    episode["observation/timestamp"] = np.array([1.0, 1.25, 1.75], dtype=np.float32)
    batch = load_rlds(write_rlds_dataset(tmp_path, [episode], n_shards=1))
    assert not batch.timestamps_synthesized
    assert batch.timestamp_s.tolist() == [1.0, 1.25, 1.75]
    assert not any("synthesized" in w for w in batch.warnings)


def test_record_with_two_episodes_is_split_at_is_first(tmp_path):
    episode = {
        "action": np.arange(20, dtype=np.float32).reshape(10, 2),
        "is_first": np.array([1, 0, 0, 0, 1, 0, 0, 0, 0, 0], dtype=bool),
        "is_last": np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 1], dtype=bool),
    }
    batch = load_rlds(write_rlds_dataset(tmp_path, [episode], n_shards=1))
    assert batch.lengths.tolist() == [4, 6]
    assert batch.action[4].tolist() == [8.0, 9.0]  # row 4 = values 8, 9
    assert any("holds 2 episodes" in w for w in batch.warnings)


def test_dict_action_is_concatenated_in_features_json_order(tmp_path):
    episode = {
        "action/world_vector": np.ones((2, 3), dtype=np.float32),
        "action/rotation_delta": np.full((2, 3), 2.0, dtype=np.float32),
        "action/gripper_closedness_action": np.full((2, 1), 3.0, dtype=np.float32),
    }
    batch = load_rlds(write_rlds_dataset(tmp_path, [episode], n_shards=1))
    # the fixture writes features.json keys sorted: gripper..., rotation_delta, world_vector
    assert batch.action[0].tolist() == [3.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0]
    assert batch.action_names[:2] == ("gripper_closedness_action", "rotation_delta_0")


def test_action_and_state_keys_can_be_chosen(tmp_path):
    episode = _episode(0, n_steps=3)
    episode["observation/joint_velocity"] = np.full((3, 2), 5.0, dtype=np.float32)
    path = write_rlds_dataset(tmp_path, [episode], n_shards=1)
    batch = load_rlds(path, action_key="observation/joint_velocity", state_key="steps/action")
    assert batch.action.tolist() == [[5.0, 5.0]] * 3
    np.testing.assert_array_equal(batch.state, episode["action"])


def test_state_is_the_first_observation_key_containing_state(tmp_path):
    episode = {
        "action": np.zeros((2, 2), dtype=np.float32),
        "observation/robot_state": np.full((2, 4), 7.0, dtype=np.float32),
        "observation/wrist_image": [b"png", b"png"],
    }
    batch = load_rlds(write_rlds_dataset(tmp_path, [episode], n_shards=1))
    assert batch.state.tolist() == [[7.0] * 4] * 2
    del episode["observation/robot_state"]
    assert load_rlds(write_rlds_dataset(tmp_path / "b", [episode], n_shards=1)).state is None


def test_sequence_example_records_are_read(tmp_path):
    steps = [np.array([float(i), 10.0 + i], dtype=np.float32) for i in range(3)]
    record = encode_sequence_example(
        {"episode_metadata/id": np.array([4])},
        {"action": steps, "is_first": [np.array([1]), np.array([0]), np.array([0])]},
    )
    (tmp_path / "dataset_info.json").write_text(json.dumps({"name": "seq", "version": "0.1.0"}))
    (tmp_path / "seq-train.tfrecord-00000-of-00001").write_bytes(frame_records([record]))
    batch = load_rlds(tmp_path)
    assert batch.action.tolist() == [[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]]
    assert any("no features.json" in w for w in batch.warnings)


def test_declared_shard_lengths_disagreeing_with_files_is_a_warning(tmp_path):
    splits = [{"name": "train", "shardLengths": ["3", "3"]}]
    batch = load_rlds(
        write_rlds_dataset(tmp_path, [_episode(0), _episode(1)], info_extra={"splits": splits})
    )
    assert batch.n_episodes == 2
    assert any("declares 6 episodes" in w and "2 records found" in w for w in batch.warnings)


# ---- bad input -----------------------------------------------------------------------------
def test_flipped_data_byte_fails_crc_naming_shard_and_record(tmp_path):
    episodes = [_episode(0), _episode(1), _episode(2)]
    path = write_rlds_dataset(tmp_path, episodes, n_shards=1)
    shard = path / "toy-train.tfrecord-00000-of-00001"
    blob = bytearray(shard.read_bytes())
    at = bytes(blob).index(episodes[1]["action"].tobytes())  # record 1's packed action floats
    blob[at] ^= 0x01  # lowest mantissa bit of action[0, 0] of episode 1
    shard.write_bytes(bytes(blob))
    with pytest.raises(DatasetError, match=r"CRC mismatch .*00000-of-00001, record 1 \(data\)"):
        load_rlds(path)
    unchecked = load_rlds(path, verify_crc=False)
    changed = np.flatnonzero(unchecked.action.ravel() != np.concatenate(
        [e["action"] for e in episodes]).ravel())  # fmt: skip
    assert changed.tolist() == [5 * 7]  # episode 1 starts at row 5 (5 steps x 7 dims before)


def test_truncated_shard_names_the_shard(tmp_path):
    path = write_rlds_dataset(tmp_path, [_episode(0), _episode(1), _episode(2), _episode(3)])
    shard = path / SHARD1
    shard.write_bytes(shard.read_bytes()[:-10])
    with pytest.raises(
        DatasetError, match=rf"truncated TFRecord shard 1.0.0/{SHARD1}: record 1 at byte"
    ) as info:
        load_rlds(tmp_path / "toy")
    assert info.value.path.name == SHARD1


def test_action_width_disagreeing_with_features_json_names_both(tmp_path):
    episodes = [_episode(0, n_steps=100, action_dims=6)]
    features = _features_with_action_shape(episodes[0], 7)
    path = write_rlds_dataset(tmp_path, episodes, n_shards=1, features=features)
    # 100 steps x 6 = 600 values where features.json promises 7 per step
    with pytest.raises(SchemaError, match=r"shape \[7\] \(7 values per step\); found 600 values "
                       r"for 100 steps \(6 per step\) in toy-train"):  # fmt: skip
        load_rlds(path)


def _features_with_action_shape(episode: dict, width: int) -> dict:
    spec = features_json(episode)
    steps = spec["featuresDict"]["features"]["steps"]["sequence"]["feature"]
    steps["featuresDict"]["features"]["action"]["tensor"]["shape"] = {"dimensions": [str(width)]}
    return spec


def test_missing_action_key_lists_keys_found(tmp_path):
    episode = _episode(0)
    del episode["action"]
    path = write_rlds_dataset(tmp_path, [episode], n_shards=1)
    with pytest.raises(SchemaError, match=r"expected action key 'steps/action'.*found keys:.*"
                       r"steps/observation/state \(float_list\)"):  # fmt: skip
        load_rlds(path)
    with pytest.raises(SchemaError, match=r"expected state key 'joints'.*steps/reward"):
        load_rlds(path, action_key="reward", state_key="joints")


def test_image_bytes_as_action_is_a_schema_error(tmp_path):
    path = write_rlds_dataset(tmp_path, [_episode(0)], n_shards=1)
    with pytest.raises(SchemaError, match=r"'steps/observation/image'.*found bytes_list"):
        load_rlds(path, action_key="observation/image")


def test_record_that_is_not_an_example_is_a_dataset_error(tmp_path):
    (tmp_path / "features.json").write_text(json.dumps({"featuresDict": {"features": {}}}))
    (tmp_path / "x-train.tfrecord-00000-of-00001").write_bytes(frame_records([b"\x0a\x05ab"]))
    with pytest.raises(DatasetError, match=r"record 0; cannot decode"):
        load_rlds(tmp_path)
