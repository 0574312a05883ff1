"""TFRecord framing: split a shard into records and check their masked CRC32C checksums.

A TFRecord file is a plain concatenation of records, each framed as::

    uint64  length               little-endian
    uint32  masked_crc32c(length bytes)
    byte    data[length]
    uint32  masked_crc32c(data)

with ``masked(crc) = ((crc >> 15) | (crc << 17)) + 0xA282EAD8 (mod 2**32)``
(TensorFlow ``tensorflow/core/lib/hash/crc32c.h``, ``Mask``).

CRC32C (Castagnoli, reflected polynomial 0x82F63B78) is computed here without any
compiled extension. A byte-at-a-time Python loop runs at ~11 MB/s, too slow for real
shards, so :func:`crc32c_many` vectorizes *across* data instead: every record is cut into
fixed-size chunks, all chunks are hashed at once (slicing-by-4, one numpy step per 4-byte
column), and the chunk CRCs of a record are combined with the linearity of CRCs over
GF(2): ``crc(A || B) = shift_|B|(crc(A)) xor crc(B)`` for the raw (zero-init) CRC. The
``0xFFFFFFFF`` initial register is folded in by XOR-ing it into the first four data bytes,
which is the same linear map. Throughput is ~65-165 MB/s on one core (vs ~11 MB/s for
the byte loop).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import DatasetError

__all__ = ["RecordSpans", "crc32c", "crc32c_many", "masked_crc32c", "split_records"]

_POLY = 0x82F63B78
_MASK_DELTA = 0xA282EAD8
_HEADER = struct.Struct("<QI")
_CHUNK_BYTES = 256  # bytes per hashed chunk (multiple of 4); trades loop count vs padding


def _byte_tables() -> NDArray[np.uint32]:
    """Slicing-by-4 tables, shape (4, 256): ``[k][b]`` = CRC of byte b then k zero bytes."""
    table = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        table = np.where(table & 1, (table >> 1) ^ np.uint32(_POLY), table >> 1).astype(np.uint32)
    tables = [table]
    for _ in range(3):
        prev = tables[-1]
        tables.append((prev >> 8) ^ table[prev & 0xFF])
    return np.stack(tables)


_TABLES = _byte_tables()
_BITS = ((np.arange(256)[:, None] >> np.arange(8)) & 1).astype(bool)  # (256, 8)


def _apply(operator: NDArray[np.uint32], crc: NDArray[np.uint32]) -> NDArray[np.uint32]:
    """Apply a linear map on 32-bit registers given as 4 byte tables, shape (4, 256)."""
    return (
        operator[0][crc & 0xFF]
        ^ operator[1][(crc >> 8) & 0xFF]
        ^ operator[2][(crc >> 16) & 0xFF]
        ^ operator[3][crc >> 24]
    )


def _operator_from_images(images: NDArray[np.uint32]) -> NDArray[np.uint32]:
    """Byte tables (4, 256) of the linear map sending bit i to ``images[i]``."""
    blocks = np.where(_BITS[None, :, :], images.reshape(4, 1, 8), np.uint32(0))
    return np.bitwise_xor.reduce(blocks, axis=2).astype(np.uint32)


@lru_cache(maxsize=1)
def _zero_shift_operators(n_levels: int = 48) -> tuple[NDArray[np.uint32], ...]:
    """Operators advancing a raw register over ``_CHUNK_BYTES * 2**k`` zero bytes, k < n_levels."""
    basis = np.uint32(1) << np.arange(32, dtype=np.uint32)
    images = basis
    for _ in range(_CHUNK_BYTES):  # one zero byte at a time
        images = (images >> 8) ^ _TABLES[0][images & 0xFF]
    operators = [_operator_from_images(images)]
    for _ in range(n_levels - 1):
        operators.append(_operator_from_images(_apply(operators[-1], _apply(operators[-1], basis))))
    return tuple(operators)


def _pad_records(
    data: NDArray[np.uint8], starts: NDArray[np.int64], lengths: NDArray[np.int64]
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """Right-align every record in whole chunks (leading zeros leave a raw CRC unchanged)."""
    n_chunks = np.maximum((lengths + _CHUNK_BYTES - 1) // _CHUNK_BYTES, 1)
    chunk_offsets = np.zeros(lengths.size + 1, dtype=np.int64)
    np.cumsum(n_chunks, out=chunk_offsets[1:])
    padded = np.zeros(int(chunk_offsets[-1]) * _CHUNK_BYTES, dtype=np.uint8)
    dest = chunk_offsets[1:] * _CHUNK_BYTES - lengths
    for begin, start, length in zip(dest.tolist(), starts.tolist(), lengths.tolist(), strict=True):
        padded[begin : begin + length] = data[start : start + length]
    # Initial register 0xFFFFFFFF == XOR of 0xFF into the first four data bytes.
    padded[dest[:, None] + np.arange(4)] ^= np.uint8(0xFF)
    return padded, chunk_offsets


def crc32c_many(
    data: NDArray[np.uint8] | bytes, starts: NDArray[np.int64], lengths: NDArray[np.int64]
) -> NDArray[np.uint32]:
    """CRC32C of many byte ranges of one buffer, vectorized across all of them.

    Parameters
    ----------
    data : ndarray of uint8 or bytes
        The buffer holding every range.
    starts, lengths : ndarray of shape (n_ranges,), int64
        Byte offset and length of each range.

    Returns
    -------
    ndarray of shape (n_ranges,), uint32
        Standard (unmasked) CRC32C of each range; ``crc32c(b"123456789") == 0xE3069283``.
    """
    data = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes | bytearray) else data
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    out = np.zeros(starts.size, dtype=np.uint32)
    short = lengths < 4
    for i in np.flatnonzero(short).tolist():  # the init trick needs 4 bytes; rare
        out[i] = crc32c(data[starts[i] : starts[i] + lengths[i]].tobytes())
    long_rows = np.flatnonzero(~short)
    if long_rows.size == 0:
        return out
    padded, chunk_offsets = _pad_records(data, starts[long_rows], lengths[long_rows])
    columns = np.ascontiguousarray(padded.view("<u4").reshape(-1, _CHUNK_BYTES // 4).T)
    crc = np.zeros(columns.shape[1], dtype=np.uint32)
    t0, t1, t2, t3 = _TABLES
    for column in columns:  # slicing-by-4 over every chunk at once
        crc ^= column
        crc = t3[crc & 0xFF] ^ t2[(crc >> 8) & 0xFF] ^ t1[(crc >> 16) & 0xFF] ^ t0[crc >> 24]
    n_chunks = np.diff(chunk_offsets)
    chunks_after = np.repeat(chunk_offsets[1:], n_chunks) - 1 - np.arange(crc.size)
    operators = _zero_shift_operators()
    level = 0
    while chunks_after.any():
        rows = np.flatnonzero(chunks_after & 1)
        crc[rows] = _apply(operators[level], crc[rows])
        chunks_after >>= 1
        level += 1
    out[long_rows] = np.bitwise_xor.reduceat(crc, chunk_offsets[:-1]) ^ np.uint32(0xFFFFFFFF)
    return out


def crc32c(data: bytes) -> int:
    """CRC32C of one byte string, byte-at-a-time (reference and short-input path)."""
    crc = 0xFFFFFFFF
    table = _TABLES[0].tolist()
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc ^ 0xFFFFFFFF


def masked_crc32c(crc: NDArray[np.uint32] | int) -> NDArray[np.uint32] | int:
    """TFRecord's masked CRC: rotate right by 15 bits, add 0xA282EAD8 (mod 2**32)."""
    if isinstance(crc, int):
        return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF
    crc = np.asarray(crc, dtype=np.uint32)
    with np.errstate(over="ignore"):
        return ((crc >> 15) | (crc << 17)) + np.uint32(_MASK_DELTA)


@dataclass(frozen=True)
class RecordSpans:
    """Where each record's data lies in a shard buffer.

    Attributes
    ----------
    starts, lengths : ndarray of shape (n_records,), int64
        Byte offset and length of each record's data.
    """

    starts: NDArray[np.int64]
    lengths: NDArray[np.int64]

    @property
    def n_records(self) -> int:
        """Number of records."""
        return int(self.starts.size)


def split_records(
    buffer: bytes, *, name: str, path: str | Path | None = None, verify_crc: bool = True
) -> RecordSpans:
    """Frame a whole TFRecord shard into records, optionally checking both CRCs of each.

    Parameters
    ----------
    buffer : bytes
        The shard's contents.
    name : str
        Shard name for messages (relative to the dataset root).
    path : path-like, optional
        The shard's path, stored on raised errors (default ``name``).
    verify_crc : bool, default=True
        Check the masked CRC32C of every length header and every record's data.

    Returns
    -------
    RecordSpans

    Raises
    ------
    DatasetError
        The shard is truncated (a header or record runs past the end of the file) or a
        checksum does not match; the message names the shard and the record number.
    """
    size = len(buffer)
    starts: list[int] = []
    lengths: list[int] = []
    pos = 0
    while pos < size:
        record = len(starts)
        if pos + 12 > size:
            raise DatasetError(
                f"truncated TFRecord shard {name}: record {record} needs a 12-byte header at "
                f"byte {pos}; only {size - pos} bytes are left (file size {size})",
                path=path or name,
            )
        length, _ = _HEADER.unpack_from(buffer, pos)
        end = pos + 12 + length + 4
        if end > size:
            raise DatasetError(
                f"truncated TFRecord shard {name}: record {record} at byte {pos} declares "
                f"{length} data bytes (+16 framing) but only {size - pos} bytes are left "
                f"(file size {size})",
                path=path or name,
            )
        starts.append(pos + 12)
        lengths.append(length)
        pos = end
    spans = RecordSpans(np.array(starts, dtype=np.int64), np.array(lengths, dtype=np.int64))
    if verify_crc and spans.n_records:
        _verify(np.frombuffer(buffer, dtype=np.uint8), spans, name=name, path=path or name)
    return spans


def _verify(data: NDArray[np.uint8], spans: RecordSpans, *, name: str, path: str | Path) -> None:
    """Compare stored and computed masked CRCs of headers and data, vectorized."""
    header_starts = spans.starts - 12
    stored_header = data[header_starts[:, None] + np.arange(8, 12)].copy().view("<u4")[:, 0]
    tail_starts = spans.starts + spans.lengths
    stored_data = data[tail_starts[:, None] + np.arange(4)].copy().view("<u4")[:, 0]
    computed_header = masked_crc32c(
        crc32c_many(data, header_starts, np.full_like(header_starts, 8))
    )
    computed_data = masked_crc32c(crc32c_many(data, spans.starts, spans.lengths))
    for label, stored, computed in (
        ("length header", stored_header, computed_header),
        ("data", stored_data, computed_data),
    ):
        bad = np.flatnonzero(stored != computed)
        if bad.size:
            record = int(bad[0])
            raise DatasetError(
                f"CRC mismatch in TFRecord shard {name}, record {record} ({label}): stored masked "
                f"CRC32C 0x{int(stored[record]):08x}, computed 0x{int(computed[record]):08x} "
                f"({bad.size} of {spans.n_records} records bad); the shard is corrupt",
                path=path or name,
            )
