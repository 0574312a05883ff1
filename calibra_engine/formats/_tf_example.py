"""Protobuf wire-format decoding of ``tf.train.Example`` and ``tf.train.SequenceExample``.

Only the handful of messages of ``tensorflow/core/example/{example,feature}.proto`` are
needed, so they are decoded directly from the wire format (varints and length-delimited
fields, https://protobuf.dev/programming-guides/encoding/) instead of through TensorFlow::

    Example         { Features features = 1; }
    SequenceExample { Features context = 1; FeatureLists feature_lists = 2; }
    Features        { map<string, Feature> feature = 1; }       // entry: key = 1, value = 2
    FeatureLists    { map<string, FeatureList> feature_list = 1; }
    FeatureList     { repeated Feature feature = 1; }
    Feature         { oneof kind { BytesList bytes_list = 1; FloatList float_list = 2;
                                   Int64List int64_list = 3; } }
    BytesList { repeated bytes value = 1; }
    FloatList { repeated float value = 1 [packed = true]; }
    Int64List { repeated int64 value = 1 [packed = true]; }

Parsing only records *where* each feature's list lies in the buffer (:class:`RawFeature`);
values are decoded on demand, so image bytes are never touched. Packed floats become a
zero-copy ``np.frombuffer`` view and packed varints are decoded vectorized.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BYTES",
    "FLOAT",
    "INT64",
    "KIND_NAMES",
    "RawFeature",
    "WireFormatError",
    "decode_floats",
    "decode_int64s",
    "parse_record",
]

BYTES, FLOAT, INT64 = 1, 2, 3
KIND_NAMES = {0: "empty", BYTES: "bytes_list", FLOAT: "float_list", INT64: "int64_list"}


class WireFormatError(ValueError):
    """The bytes are not a well-formed protobuf message of the expected type."""


@dataclass(frozen=True)
class RawFeature:
    """One feature of a record, still encoded.

    Attributes
    ----------
    kind : int
        ``BYTES``, ``FLOAT``, ``INT64`` or 0 (a Feature with no list set).
    spans : tuple of (int, int)
        ``(start, end)`` of the encoded list message(s) in the record buffer: one for an
        Example feature, one per step for a SequenceExample feature list.
    """

    kind: int
    spans: tuple[tuple[int, int], ...]


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    byte = buf[pos]
    if byte < 0x80:
        return byte, pos + 1
    result = byte & 0x7F
    shift = 7
    pos += 1
    while True:
        if pos >= len(buf):
            raise WireFormatError("varint runs past the end of the buffer")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if byte < 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise WireFormatError("varint longer than 10 bytes")


def _fields(buf: bytes, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(field_number, wire_type, value_or_start, value_end)`` in ``buf[start:end]``."""
    pos = start
    while pos < end:
        tag, pos = _varint(buf, pos)
        field, wire_type = tag >> 3, tag & 7
        if wire_type == 2:
            length, pos = _varint(buf, pos)
            if pos + length > end:
                raise WireFormatError(f"field {field} of length {length} runs past its message")
            yield field, 2, pos, pos + length
            pos += length
        elif wire_type == 0:
            value, pos = _varint(buf, pos)
            yield field, 0, value, pos
        elif wire_type in (1, 5):
            size = 8 if wire_type == 1 else 4
            if pos + size > end:
                raise WireFormatError(f"fixed-width field {field} runs past its message")
            yield field, wire_type, pos, pos + size
            pos += size
        else:
            raise WireFormatError(f"unsupported wire type {wire_type} (field {field})")
    if pos != end:
        raise WireFormatError("message overruns its declared length")


def _feature_kind(buf: bytes, start: int, end: int) -> tuple[int, tuple[int, int]]:
    """The list kind and span of one ``Feature`` message (last one set wins, as in protobuf)."""
    kind, span = 0, (start, start)
    for field, wire_type, value_start, value_end in _fields(buf, start, end):
        if wire_type == 2 and field in (BYTES, FLOAT, INT64):
            kind, span = field, (value_start, value_end)
    return kind, span


def _map_entries(buf: bytes, start: int, end: int) -> Iterator[tuple[str, int, int]]:
    """Yield ``(key, value_start, value_end)`` of a ``map<string, Message>`` field 1."""
    for field, wire_type, entry_start, entry_end in _fields(buf, start, end):
        if field != 1 or wire_type != 2:
            continue
        key, value = "", (entry_end, entry_end)
        for sub, sub_type, value_start, value_end in _fields(buf, entry_start, entry_end):
            if sub == 1 and sub_type == 2:
                key = buf[value_start:value_end].decode("utf-8", errors="replace")
            elif sub == 2 and sub_type == 2:
                value = (value_start, value_end)
        yield key, value[0], value[1]


def _parse_features(buf: bytes, start: int, end: int, out: dict[str, RawFeature]) -> None:
    for key, value_start, value_end in _map_entries(buf, start, end):
        kind, span = _feature_kind(buf, value_start, value_end)
        out[key] = RawFeature(kind, (span,))


def _parse_feature_lists(buf: bytes, start: int, end: int, out: dict[str, RawFeature]) -> None:
    for key, value_start, value_end in _map_entries(buf, start, end):
        kinds: set[int] = set()
        spans = []
        for field, wire_type, step_start, step_end in _fields(buf, value_start, value_end):
            if field == 1 and wire_type == 2:
                kind, span = _feature_kind(buf, step_start, step_end)
                kinds.add(kind)
                spans.append(span)
        if len(kinds) > 1:
            raise WireFormatError(f"feature list '{key}' mixes list kinds {sorted(kinds)}")
        name = key if key.startswith("steps/") else f"steps/{key}"
        out[name] = RawFeature(kinds.pop() if kinds else 0, tuple(spans))


def parse_record(buf: bytes) -> tuple[dict[str, RawFeature], bool]:
    """Index the features of one serialized ``Example`` or ``SequenceExample``.

    Parameters
    ----------
    buf : bytes
        One record's data.

    Returns
    -------
    features : dict of str to RawFeature
        Example features by key. For a SequenceExample, context features keep their keys
        and feature lists are keyed ``steps/<key>`` (one span per step).
    is_sequence_example : bool
        True when the record has ``feature_lists`` (field 2).

    Raises
    ------
    WireFormatError
        The bytes are not a well-formed message.
    """
    features: dict[str, RawFeature] = {}
    is_sequence = False
    try:
        for field, wire_type, start, end in _fields(buf, 0, len(buf)):
            if field == 1 and wire_type == 2:
                _parse_features(buf, start, end, features)
            elif field == 2 and wire_type == 2:
                is_sequence = True
                _parse_feature_lists(buf, start, end, features)
    except IndexError as err:
        raise WireFormatError("message truncated inside a field") from err
    return features, is_sequence


def _packed_blocks(buf: bytes, spans: tuple[tuple[int, int], ...], scalar_type: int) -> list:
    """Packed blocks ``(start, end)`` and unpacked scalars of a repeated field 1."""
    pieces: list = []
    for start, end in spans:
        for field, wire_type, value_start, value_end in _fields(buf, start, end):
            if field != 1:
                continue
            if wire_type == 2:
                pieces.append((value_start, value_end))
            elif wire_type == scalar_type:
                pieces.append(value_start if scalar_type == 0 else (value_start, value_end))
    return pieces


def decode_floats(buf: bytes, feature: RawFeature) -> NDArray[np.float32]:
    """Values of a ``FloatList`` feature, shape (n_values,), float32 (zero-copy if packed once)."""
    blocks = _packed_blocks(buf, feature.spans, 5)
    if len(blocks) == 1:
        start, end = blocks[0]
        return np.frombuffer(buf, dtype="<f4", count=(end - start) // 4, offset=start)
    parts = [np.frombuffer(buf, dtype="<f4", count=(e - s) // 4, offset=s) for s, e in blocks]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)


def _decode_varints(raw: NDArray[np.uint8]) -> NDArray[np.int64]:
    """Decode a packed run of varints, vectorized; int64 two's complement like protobuf."""
    if raw.size == 0:
        return np.zeros(0, dtype=np.int64)
    is_end = raw < 0x80
    if is_end.all():
        return raw.astype(np.int64)
    if not is_end[-1]:
        raise WireFormatError("packed varints end inside a value")
    ends = np.flatnonzero(is_end)
    starts = np.concatenate(([0], ends[:-1] + 1))
    lengths = ends - starts + 1
    if lengths.max() > 10:
        raise WireFormatError("varint longer than 10 bytes")
    shift = 7 * (np.arange(raw.size) - np.repeat(starts, lengths))
    parts = (raw & 0x7F).astype(np.uint64) << shift.astype(np.uint64)
    return np.bitwise_or.reduceat(parts, starts).view(np.int64)


def decode_int64s(buf: bytes, feature: RawFeature) -> NDArray[np.int64]:
    """Values of an ``Int64List`` feature, shape (n_values,), int64."""
    data = np.frombuffer(buf, dtype=np.uint8)
    parts = []
    for piece in _packed_blocks(buf, feature.spans, 0):
        if isinstance(piece, tuple):
            parts.append(_decode_varints(data[piece[0] : piece[1]]))
        else:
            parts.append(np.array([piece], dtype=np.uint64).view(np.int64))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
