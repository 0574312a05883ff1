"""Writers for small RLDS/TFDS datasets in the real on-disk layout, without TensorFlow.

``write_rlds_dataset`` writes ``ROOT/NAME/VERSION/`` with TFRecord shards named
``NAME-SPLIT.tfrecord-0000i-of-0000n`` (proper masked CRC32C framing), ``dataset_info.json``
and ``features.json``. The protobuf encoder here is a separate, minimal wire-format
*writer* (the adapter only has a reader), so round trips test two independent halves.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.formats._tfrecord import crc32c_many, masked_crc32c

__all__ = [
    "encode_example",
    "encode_feature",
    "encode_sequence_example",
    "features_json",
    "frame_records",
    "write_rlds_dataset",
]

Value = NDArray | Sequence[bytes]
_TFDS = "tensorflow_datasets.core.features."


# ---- protobuf wire format ----------------------------------------------------------------
def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # negative int64 -> two's complement, 10 bytes
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _delimited(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def _packed_int64(values: NDArray) -> bytes:
    values = np.asarray(values, dtype=np.int64).ravel()
    if values.size and values.min() >= 0 and values.max() < 0x80:
        return values.astype(np.uint8).tobytes()  # one byte per varint
    return b"".join(_varint(int(v)) for v in values)


def encode_feature(values: Value) -> bytes:
    """A serialized ``tf.train.Feature``: floats -> float_list, ints/bools -> int64_list,
    bytes -> bytes_list (TFDS ``example_serializer._item_to_tf_feature`` rules)."""
    if not isinstance(values, np.ndarray) or values.dtype == object:
        return _delimited(1, b"".join(_delimited(1, bytes(v)) for v in values))
    if np.issubdtype(values.dtype, np.floating):
        return _delimited(2, _delimited(1, values.astype("<f4").tobytes()))
    return _delimited(3, _delimited(1, _packed_int64(values)))


def _features(features: Mapping[str, Value]) -> bytes:
    return b"".join(
        _delimited(1, _delimited(1, key.encode()) + _delimited(2, encode_feature(value)))
        for key, value in features.items()
    )


def encode_example(features: Mapping[str, Value]) -> bytes:
    """A serialized ``tf.train.Example`` with the given (flattened) features."""
    return _delimited(1, _features(features))


def encode_sequence_example(
    context: Mapping[str, Value], feature_lists: Mapping[str, Sequence[Value]]
) -> bytes:
    """A serialized ``tf.train.SequenceExample``: one Feature per step in each list."""
    lists = b"".join(
        _delimited(
            1,
            _delimited(1, key.encode())
            + _delimited(2, b"".join(_delimited(1, encode_feature(v)) for v in steps)),
        )
        for key, steps in feature_lists.items()
    )
    return _delimited(1, _features(context)) + _delimited(2, lists)


def frame_records(records: Sequence[bytes]) -> bytes:
    """TFRecord framing: length, masked CRC of length, data, masked CRC of data."""
    headers = [struct.pack("<Q", len(r)) for r in records]
    blob = np.frombuffer(b"".join(headers + list(records)), dtype=np.uint8)
    lengths = np.array([8] * len(records) + [len(r) for r in records], dtype=np.int64)
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    crcs = masked_crc32c(crc32c_many(blob, starts, lengths)).tolist()
    n = len(records)
    return b"".join(
        headers[i] + struct.pack("<I", crcs[i]) + records[i] + struct.pack("<I", crcs[n + i])
        for i in range(n)
    )


# ---- TFDS metadata -----------------------------------------------------------------------
def _leaf(value: Value) -> dict:
    if not isinstance(value, np.ndarray) or value.dtype == object:
        return {"pythonClassName": _TFDS + "text_feature.Text", "text": {}}
    shape = {"dimensions": [str(d) for d in value.shape[1:]]} if value.ndim > 1 else {}
    cls = "tensor_feature.Tensor" if value.ndim > 1 else "scalar.Scalar"
    tensor = {"shape": shape, "dtype": str(value.dtype), "encoding": "none"}
    return {"pythonClassName": _TFDS + cls, "tensor": tensor}


def _features_dict(leaves: Mapping[str, dict]) -> dict:
    tree: dict = {}
    for key, leaf in leaves.items():
        node = tree
        *parents, last = key.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = leaf

    def wrap(node: dict) -> dict:
        children = {k: (v if "pythonClassName" in v else wrap(v)) for k, v in sorted(node.items())}
        return {
            "pythonClassName": _TFDS + "features_dict.FeaturesDict",
            "featuresDict": {"features": children},
        }

    return wrap(tree)


def features_json(episode: Mapping[str, Value]) -> dict:
    """features.json for episodes shaped like ``episode`` (step keys, ``episode_metadata/*``)."""
    steps = {k: _leaf(v) for k, v in episode.items() if not k.startswith("episode_metadata/")}
    meta = {
        k.removeprefix("episode_metadata/"): _leaf(v)
        for k, v in episode.items()
        if k.startswith("episode_metadata/")
    }
    top = {
        "steps": {
            "pythonClassName": _TFDS + "dataset_feature.Dataset",
            "sequence": {"feature": _features_dict(steps), "length": "-1"},
        }
    }
    if meta:
        top["episode_metadata"] = _features_dict(meta)
    return {
        "pythonClassName": _TFDS + "features_dict.FeaturesDict",
        "featuresDict": {"features": top},
    }


def _with_flags(episode: Mapping[str, Value]) -> dict[str, Value]:
    out = dict(episode)
    n_steps = len(next(iter(v for k, v in out.items() if not k.startswith("episode_metadata/"))))
    flags = np.zeros(n_steps, dtype=bool)
    out.setdefault("is_first", np.concatenate(([True], flags[1:])))
    out.setdefault("is_last", np.concatenate((flags[1:], [True])))
    return out


def write_rlds_dataset(
    root: str | Path,
    episodes: Sequence[Mapping[str, Value]],
    *,
    name: str = "toy",
    n_shards: int = 2,
    version: str = "1.0.0",
    split: str = "train",
    add_flags: bool = True,
    features: dict | None = None,
    info_extra: Mapping | None = None,
    write_features: bool = True,
    write_info: bool = True,
) -> Path:
    """Write ``episodes`` as an RLDS dataset; returns the version directory.

    Parameters
    ----------
    root : path-like
        Where ``NAME/VERSION/`` is created.
    episodes : sequence of mapping
        One mapping per episode (= one Example). Step keys without the ``steps/`` prefix
        (``action`` (n_steps, d), ``observation/state``, ``is_first`` ...); per-episode keys
        prefixed ``episode_metadata/``. Bytes lists (images, text) are lists of bytes.
    n_shards : int, default=2
        Episodes are dealt to shards in contiguous blocks (shard 0 gets the first ones).
    add_flags : bool, default=True
        Add ``is_first`` / ``is_last`` when an episode lacks them.
    features : dict, optional
        features.json to write instead of the one derived from the first episode.
    info_extra : mapping, optional
        Extra top-level dataset_info.json fields (e.g. ``control_frequency_hz``).
    """
    version_dir = Path(root) / name / version
    version_dir.mkdir(parents=True, exist_ok=True)
    prepared = [_with_flags(e) if add_flags else dict(e) for e in episodes]
    records = [
        encode_example(
            {(k if k.startswith("episode_metadata/") else f"steps/{k}"): v for k, v in e.items()}
        )
        for e in prepared
    ]
    blocks = np.array_split(np.arange(len(records)), n_shards)
    shard_lengths = []
    n_bytes = 0
    for index, block in enumerate(blocks):
        path = version_dir / f"{name}-{split}.tfrecord-{index:05d}-of-{n_shards:05d}"
        blob = frame_records([records[i] for i in block])
        path.write_bytes(blob)
        shard_lengths.append(str(block.size))
        n_bytes += len(blob)
    if write_features:
        spec = features if features is not None else features_json(prepared[0])
        (version_dir / "features.json").write_text(json.dumps(spec, indent=2))
    if write_info:
        info = {
            "name": name,
            "version": version,
            "fileFormat": "tfrecord",
            "moduleName": f"{name}.{name}_dataset_builder",
            "splits": [
                {
                    "filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}",
                    "name": split,
                    "numBytes": str(n_bytes),
                    "shardLengths": shard_lengths,
                }
            ],
            **(info_extra or {}),
        }
        (version_dir / "dataset_info.json").write_text(json.dumps(info, indent=2))
    return version_dir
