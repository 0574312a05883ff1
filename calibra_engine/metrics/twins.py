"""Bit-identical episodes: a 64-bit content hash per episode, and twins verified by value.

A *content hash* mixes every float32 value with its (step-in-episode, dimension) slot, so
equal hashes are candidates; :func:`exact_twins` confirms them element by element, so a hash
collision never reports a duplicate. Everything runs on all episodes at once, in cache-sized
chunks of steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics.fingerprint import column_values

__all__ = ["content_hash", "exact_twins", "hash_twins"]

_GOLDEN = 0x9E3779B97F4A7C15  # SplitMix64 increment
_CHUNK_VALUES = 1 << 16  # values per chunk of hash temporaries (512 KB of uint64)
_KEY_TABLE_VALUES = 1 << 20  # content-hash slot keys precomputed up to 8 MB


def _mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finalizer applied elementwise (wrapping uint64 arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * np.uint64(0xBF58476D1CE4E5B9)
    x = x ^ (x >> np.uint64(27))
    x = x * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _slot_keys(steps: NDArray[np.int64], n_dims: int) -> NDArray[np.uint64]:
    """The hash key of each (step-in-episode, dimension) slot, shape (n, n_dims)."""
    slots = steps.astype(np.uint64)[:, None] * np.uint64(n_dims) + np.uint64(_GOLDEN)
    return _mix64(slots + np.arange(n_dims, dtype=np.uint64)[None, :])


def content_hash(batch: EpisodeBatch, *, column: str = "action") -> NDArray[np.uint64]:
    """64-bit hash of each episode's exact float32 contents (and length).

    Each value's 32 bits are mixed with its (step-in-episode, dimension) slot through a
    SplitMix64 finalizer and summed per episode modulo 2**64 (``np.add.reduceat``), so the
    hash depends on order and on every bit. ``-0.0`` is treated as ``0.0``. Equal hashes
    are *candidates*; :func:`exact_twins` verifies them element by element.

    Parameters
    ----------
    batch : EpisodeBatch
    column : str, default="action"

    Returns
    -------
    ndarray of shape (n_episodes,), uint64
    """
    values = column_values(batch, column)
    n_dims = values.shape[1]
    longest = int(batch.lengths.max()) if batch.n_episodes else 0
    table = longest * n_dims <= _KEY_TABLE_VALUES  # else the keys are mixed chunk by chunk
    keys = _slot_keys(np.arange(longest), n_dims) if table else None
    step_in_episode = batch.step_in_episode  # computed on each access
    per_step = np.zeros(batch.n_steps, dtype=np.uint64)
    step = max(1, _CHUNK_VALUES // max(n_dims, 1))
    for start in range(0, batch.n_steps, step):  # chunks of steps: cache-sized temporaries
        part = slice(start, start + step)
        chunk = np.ascontiguousarray(values[part], dtype=np.float32) + np.float32(0)
        bits = chunk.view(np.uint32).astype(np.uint64) << np.uint64(32)
        steps = step_in_episode[part]
        mixed = _mix64(bits ^ (keys[steps] if table else _slot_keys(steps, n_dims)))
        per_step[part] = mixed.sum(axis=1, dtype=np.uint64)  # wraps: the order of terms is free
    per_episode = np.add.reduceat(per_step, batch.offsets[:-1], dtype=np.uint64)
    return _mix64(per_episode ^ batch.lengths.astype(np.uint64))


def exact_twins(
    batch: EpisodeBatch,
    *,
    column: str = "action",
    fingerprints: NDArray[np.float64] | None = None,
) -> NDArray[np.int64]:
    """Earliest bit-identical episode before each episode, or -1.

    Episodes with equal :func:`content_hash` and length are grouped, and every later
    member is compared element by element with the group's first episode (one gather,
    no per-episode loop); a 64-bit hash collision therefore never reports a duplicate.
    Given the episodes' :func:`trajectory_fingerprint` rows (equal for bit-identical
    episodes) and fewer fingerprint values than steps × dimensions, a hash of those rows
    groups them first (~6x cheaper at 200 steps: 32 samples instead of every step); the
    episodes of a group that then holds episodes that differ (equal samples, different
    steps between them) are grouped again by the content hash.

    Parameters
    ----------
    batch : EpisodeBatch
    column : str, default="action"
    fingerprints : ndarray of shape (n_episodes, n_features) or None, default=None
        :func:`trajectory_fingerprint` of ``column`` (any origin and scale).

    Returns
    -------
    ndarray of shape (n_episodes,), int64
        Episode position of the earliest identical episode; -1 for the first of a group.
    """
    n_values = batch.n_steps * column_values(batch, column).shape[1]
    if fingerprints is None or fingerprints.size >= n_values:  # short episodes: hash steps
        return _twins_of_key(batch, content_hash(batch, column=column), column)[0]
    twin, unresolved = _twins_of_key(batch, _row_hash(fingerprints), column)
    if unresolved.size:  # twins share a fingerprint: these groups are settled alone
        some = batch.select(unresolved)
        within = _twins_of_key(some, content_hash(some, column=column), column)[0]
        twin[unresolved] = np.where(within >= 0, unresolved[within], -1)
    return twin


def _row_hash(rows: NDArray[np.float64]) -> NDArray[np.uint64]:
    """64-bit hash of each row's float64 bits (``-0.0`` as ``0.0``), shape (n_rows,)."""
    slot = _mix64(np.arange(rows.shape[1], dtype=np.uint64) + np.uint64(_GOLDEN))[None, :]
    out = np.empty(rows.shape[0], dtype=np.uint64)
    step = max(1, _CHUNK_VALUES // max(rows.shape[1], 1))
    for start in range(0, rows.shape[0], step):  # chunks of rows: cache-sized temporaries
        part = np.ascontiguousarray(rows[start : start + step], dtype=np.float64) + 0.0
        out[start : start + step] = _mix64(part.view(np.uint64) ^ slot).sum(axis=1, dtype=np.uint64)
    return _mix64(out)


def _twins_of_key(
    batch: EpisodeBatch, keys: NDArray[np.uint64], column: str
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Twins among episodes of equal key and length; members of groups where one failed.

    The second array (ascending positions) lists every member of each group in which some
    episode differs from the group's first: with a content hash, a 64-bit collision.
    """
    twin = hash_twins(keys, batch.lengths)
    group_first = np.where(twin >= 0, twin, np.arange(batch.n_episodes))
    candidates = np.flatnonzero(twin >= 0)
    if candidates.size == 0:
        return twin, candidates
    bits = (column_values(batch, column) + np.float32(0)).view(np.uint32)  # -0.0 == 0.0
    lengths = batch.lengths[candidates]
    within = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    rows = np.repeat(batch.offsets[candidates], lengths) + within
    twin_rows = np.repeat(batch.offsets[twin[candidates]], lengths) + within
    mismatch = (bits[rows] != bits[twin_rows]).any(axis=1)
    starts = np.cumsum(lengths) - lengths
    confirmed = np.add.reduceat(mismatch.astype(np.int64), starts) == 0
    failed_first = np.unique(twin[candidates[~confirmed]])
    twin[candidates[~confirmed]] = -1  # a 64-bit hash collision: not a duplicate
    return twin, np.flatnonzero(np.isin(group_first, failed_first))


def hash_twins(hashes: NDArray[np.uint64], lengths: NDArray[np.int64]) -> NDArray[np.int64]:
    """Earliest episode with the same hash and length, or -1 (no element check).

    :func:`exact_twins` confirms these candidates value by value; the streamed audit, whose
    twins may sit in different chunks, takes them as they are: two distinct episodes
    collide with probability about n_episodes² / 2⁶⁵ (1e-9 at 200k episodes).
    """
    positions = np.arange(hashes.size)
    order = np.lexsort((positions, lengths, hashes))
    key_changes = np.ones(order.size, dtype=bool)
    key_changes[1:] = (np.diff(hashes[order]) != 0) | (np.diff(lengths[order]) != 0)
    first = order[np.flatnonzero(key_changes)[np.cumsum(key_changes) - 1]]
    twin = np.full(hashes.size, -1, dtype=np.int64)
    twin[order] = np.where(first != order, first, -1)
    return twin
