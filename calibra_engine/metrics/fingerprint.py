"""Episode fingerprints: trajectory resamples and content hashes, and search among them.

A *trajectory fingerprint* resamples every episode at the same number of evenly spaced
positions, so episodes of any length become points in one feature space (near-duplicate
search, novelty, coreset features); :func:`fingerprint_neighbors` finds close points
(exactly in numpy up to 8,192 rows, with a k-d tree above), never an N×N matrix. A *content hash* identifies bit-identical episodes.
Everything runs on all episodes at once from the flat columns and ``offsets``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics.exact_neighbors import EXACT_MAX_ROWS, exact_neighbors
from calibra_engine.metrics.scales import DatasetScales, dataset_scales
from calibra_engine.metrics.tail_quantiles import selected_median
from calibra_engine.metrics.tree_search import _nearest, _query, _space

__all__ = [
    "FingerprintNeighbors",
    "column_values",
    "content_hash",
    "dataset_median",
    "exact_twins",
    "fingerprint_neighbors",
    "trajectory_fingerprint",
]

_GOLDEN = 0x9E3779B97F4A7C15  # SplitMix64 increment
_LONG_COLUMN = 16_384  # from here the median brackets the middle of each column
_CHUNK_VALUES = 1 << 16  # float64 values per chunk of fingerprint temporaries (512 KB)
_KEY_TABLE_VALUES = 1 << 20  # content-hash slot keys precomputed up to 8 MB


def column_values(batch: EpisodeBatch, column: str) -> NDArray[np.float32]:
    """The per-step column ``column`` (``"action"``, ``"state"`` or an extra) of ``batch``.

    Raises
    ------
    SchemaError
        The batch has no such column.
    """
    if column == "action":
        return batch.action
    if column == "state":
        if batch.state is None:
            raise SchemaError(
                f"expected a 'state' column; this batch ({batch.source.path}) has none"
            )
        return batch.state
    if column in batch.extras:
        return np.asarray(batch.extras[column])
    raise SchemaError(
        f"expected column 'action', 'state' or one of the extras "
        f"{sorted(batch.extras)}; found request for '{column}'"
    )


def column_range(scales: DatasetScales, column: str, n_dims: int) -> NDArray[np.float64]:
    """The dataset range scale for ``column`` (ones for extras, which have no scale)."""
    if column == "action":
        return scales.action_range
    if column == "state" and scales.state_range is not None:
        return scales.state_range
    return np.ones(n_dims)


def column_step(scales: DatasetScales, column: str, n_dims: int) -> NDArray[np.float64]:
    """The dataset step scale for ``column`` (ones for extras, which have no scale)."""
    if column == "action":
        return scales.action_step
    if column == "state" and scales.state_step is not None:
        return scales.state_step
    return np.ones(n_dims)


def dataset_median(values: NDArray) -> NDArray[np.float64]:
    """Per-dimension median over finite values, shape (d,); 0 where a dimension has none."""
    values = np.asarray(values)
    finite = np.isfinite(values)
    if finite.all():
        if not values.shape[0]:
            return np.zeros(values.shape[1])
        if values.shape[0] >= _LONG_COLUMN:  # bracket the middle: no full partitions
            return selected_median(values)
        return np.median(values, axis=0).astype(np.float64)
    out = np.zeros(values.shape[1])
    for dim in range(values.shape[1]):  # loop over dimensions only (d is small)
        kept = values[finite[:, dim], dim]
        if kept.size:
            out[dim] = np.median(kept)
    return out


def trajectory_fingerprint(
    batch: EpisodeBatch,
    *,
    n_points: int = 32,
    column: str = "action",
    scales: DatasetScales | None = None,
    center: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Resampled, normalized trajectory of every episode, flattened to one row each.

    Episode ``e`` of ``L`` steps is sampled at positions ``k (L - 1) / (n_points - 1)``
    for ``k = 0..n_points-1`` by linear interpolation between the two neighbouring
    steps, then each dimension is centred by the dataset median and divided by the
    dataset range scale (``scales.action_range`` or ``scales.state_range``). A one-step
    episode repeats its only step.

    Parameters
    ----------
    batch : EpisodeBatch
        Episodes to fingerprint.
    n_points : int, default=32
        Samples per episode (at least 2).
    column : str, default="action"
        Per-step column of shape (n_steps, d).
    scales : DatasetScales or None, default=None
        Dataset scales; measured on ``batch`` when None.
    center : ndarray of shape (d,) or None, default=None
        Per-dimension origin subtracted before scaling; the median of ``batch`` when None.
        Callers that compare fingerprints of different batches (watch, streaming) pass
        one origin for all of them.

    Returns
    -------
    ndarray of shape (n_episodes, n_points * d)
        Row ``e`` is ``[x_0[0..d), x_1[0..d), ...]`` (sample-major), unit-free. A row is
        entirely NaN when any step used by its interpolation holds NaN or inf; callers
        (near-duplicate search, novelty) skip NaN rows.

    Raises
    ------
    OptionError
        ``n_points`` < 2.
    SchemaError
        ``column`` does not exist.
    """
    if n_points < 2:
        raise OptionError(f"n_points must be at least 2; found {n_points}")
    values = column_values(batch, column)
    n_dims = values.shape[1]
    scales = dataset_scales(batch) if scales is None else scales
    origin = dataset_median(values) if center is None else center
    unit = column_range(scales, column, n_dims)
    out = np.empty((batch.n_episodes, n_points, n_dims))
    positions = np.linspace(0.0, 1.0, n_points)[None, :]
    rows = max(1, _CHUNK_VALUES // (n_points * max(n_dims, 1)))
    for start in range(0, batch.n_episodes, rows):  # chunks of episodes: cache-sized temporaries
        part = slice(start, start + rows)
        _resample(values, batch.offsets[start : start + rows + 1], positions, out[part])
        with np.errstate(invalid="ignore", over="ignore"):
            out[part] -= origin
            out[part] /= unit
    return out.reshape(batch.n_episodes, n_points * n_dims)


def _resample(
    values: NDArray, offsets: NDArray[np.int64], positions: NDArray[np.float64], out: NDArray
) -> None:
    """Linear interpolation of each episode at ``positions`` (fractions) into ``out`` (e, k, d).

    A row is all NaN when a step it interpolates between is non-finite.
    """
    last = (offsets[1:] - offsets[:-1] - 1).astype(np.float64)
    within = last[:, None] * positions  # step within episode
    below = np.floor(within)
    fraction = (within - below)[..., None]  # independent of where the episode is stored
    low = offsets[:-1, None] + below.astype(np.int64)
    high = np.minimum(low + 1, offsets[1:, None] - 1)
    low_values = values[low].astype(np.float64)
    out[...] = values[high]
    bad = ~(np.isfinite(low_values) & np.isfinite(out)).all(axis=(1, 2))
    with np.errstate(invalid="ignore", over="ignore"):
        out -= low_values
        out *= fraction
        out += low_values
    out[bad] = np.nan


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
    positions = np.arange(batch.n_episodes)
    order = np.lexsort((positions, batch.lengths, keys))
    key_changes = np.ones(order.size, dtype=bool)
    key_changes[1:] = (np.diff(keys[order]) != 0) | (np.diff(batch.lengths[order]) != 0)
    first = order[np.flatnonzero(key_changes)[np.cumsum(key_changes) - 1]]
    twin = np.full(batch.n_episodes, -1, dtype=np.int64)
    twin[order] = np.where(first != order, first, -1)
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
    group_first = np.empty(batch.n_episodes, dtype=np.int64)
    group_first[order] = first
    return twin, np.flatnonzero(np.isin(group_first, failed_first))


@dataclass(frozen=True)
class FingerprintNeighbors:
    """Neighbours of every fingerprint row among the other rows.

    Attributes
    ----------
    nearest_distance : ndarray of shape (n_episodes,)
        Euclidean distance to the (approximately) nearest other row; NaN where the row is
        non-finite or no other finite row exists.
    nearest_position : ndarray of shape (n_episodes,), int64
        Its row, or -1.
    within_distance : ndarray of shape (n_episodes, max_neighbors)
        Every other row within ``radius`` (up to ``max_neighbors``), ascending; NaN past
        the last one. Shape (n_episodes, 0) when no radius was given.
    within_position : ndarray of shape (n_episodes, max_neighbors), int64
        Their rows; -1 past the last one.
    """

    nearest_distance: NDArray[np.float64]
    nearest_position: NDArray[np.int64]
    within_distance: NDArray[np.float64]
    within_position: NDArray[np.int64]


def fingerprint_neighbors(
    fingerprints: NDArray[np.float64],
    *,
    radius: float | None = None,
    max_neighbors: int = 8,
    n_candidates: int = 8,
    n_components: int = 8,
    eps: float = 1.0,
) -> FingerprintNeighbors:
    """Nearest other row, and all rows within ``radius``, without an N×N distance matrix.

    Up to :data:`~calibra_engine.metrics.exact_neighbors.EXACT_MAX_ROWS` finite rows
    (8,192) the search is **exact** and runs in numpy alone
    (:func:`~calibra_engine.metrics.exact_neighbors.exact_neighbors`: lower bounds from a
    32-D orthonormal projection, full distances only for the pairs they do not rule out),
    unless those bounds leave over 512 candidates per row (thousands of near-identical
    rows). Above, or then, rows are projected onto their top ``n_components`` principal directions
    (estimated on at most ~1024 rows) and indexed by a ``scipy.spatial.cKDTree`` there;
    k-d trees slow down sharply past ~8 dimensions. Candidates from the tree are re-ranked
    by their exact distance in the full space.

    - *Nearest*: exact up to 8,192 rows (lowest row on a tie). Above, ``n_candidates``
      ``(1 + eps)``-approximate neighbours in the projection, the best in the full space
      winning: a true distance to a real row, never below the true nearest distance, and
      above it when the true neighbour is not proposed (high-dimensional fingerprints of
      unrelated episodes).
    - *Within radius* (exact up to the cap; nearest first): a projection never lengthens a
      distance, so a radius-bounded query in the projection returns every row that can lie
      within ``radius``. Above 8,192 rows, the cap keeps the rows nearest in the projection.

    Parameters
    ----------
    fingerprints : ndarray of shape (n_episodes, n_features)
        Rows holding any NaN or inf are skipped.
    radius : float or None, default=None
        Search radius in fingerprint units; None skips the radius search.
    max_neighbors : int, default=8
        Cap on the rows returned within ``radius``.
    n_candidates : int, default=8
        Tree search only (above 8,192 rows), as ``n_components`` and ``eps``.
    n_components : int, default=8
    eps : float, default=1.0
        Approximation factor of the tree's nearest search (scipy ``query(eps=...)``).

    Returns
    -------
    FingerprintNeighbors
    """
    points = np.asarray(fingerprints, dtype=np.float64)
    finite = np.isfinite(points).all(axis=1)
    if np.count_nonzero(finite) <= EXACT_MAX_ROWS:
        found = _exact(points, finite, radius=radius, max_neighbors=max_neighbors)
        if found is not None:
            return found
    space = _space(points, n_components)
    nearest_distance, nearest_position = _nearest(
        space, points.shape[0], n_candidates=n_candidates, eps=eps
    )
    n_within = 0 if radius is None else max_neighbors
    within_distance, within_position = _query(
        space, points.shape[0], n_neighbors=n_within, radius=np.inf if radius is None else radius
    )
    if n_within:  # the exact radius search can beat the approximate nearest
        closer = within_distance[:, 0] < nearest_distance
        nearest_distance[closer] = within_distance[closer, 0]
        nearest_position[closer] = within_position[closer, 0]
    return FingerprintNeighbors(
        nearest_distance, nearest_position, within_distance, within_position
    )


def _exact(
    points: NDArray[np.float64],
    finite: NDArray[np.bool_],
    *,
    radius: float | None,
    max_neighbors: int,
) -> FingerprintNeighbors | None:
    """:func:`fingerprint_neighbors` by :func:`exact_neighbors` over the finite rows, or None."""
    rows = np.flatnonzero(finite)
    clean = points if rows.size == points.shape[0] else points[rows]
    n_within = 0 if radius is None or not radius > 0 else max_neighbors
    found = exact_neighbors(clean, radius=0.0 if radius is None else radius, n_within=n_within)
    if found is None:
        return None
    nearest, nearest_at, within, within_at = found
    out = FingerprintNeighbors(
        np.full(points.shape[0], np.nan),
        np.full(points.shape[0], -1, dtype=np.int64),
        np.full((points.shape[0], 0 if radius is None else max_neighbors), np.nan),
        np.full((points.shape[0], 0 if radius is None else max_neighbors), -1, dtype=np.int64),
    )
    out.nearest_distance[rows] = nearest
    out.nearest_position[rows] = np.where(nearest_at >= 0, rows[nearest_at], -1)
    out.within_distance[rows, :n_within] = within
    out.within_position[rows, :n_within] = np.where(within_at >= 0, rows[within_at], -1)
    return out
