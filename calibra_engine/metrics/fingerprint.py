"""Episode fingerprints: fixed-length trajectory resamples and exact content hashes.

A *trajectory fingerprint* resamples every episode at the same number of evenly spaced
positions, so episodes of any length become points in one feature space (near-duplicate
search, novelty, coreset features). A *content hash* identifies byte-identical episodes.
Both are computed for all episodes at once from the flat columns and ``offsets``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError, SchemaError
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = [
    "column_values",
    "content_hash",
    "dataset_median",
    "nearest_other",
    "neighbors_within",
    "trajectory_fingerprint",
]

_GOLDEN = 0x9E3779B97F4A7C15  # SplitMix64 increment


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
    starts = batch.offsets[:-1].astype(np.float64)
    last = (batch.lengths - 1).astype(np.float64)
    position = starts[:, None] + last[:, None] * np.linspace(0.0, 1.0, n_points)[None, :]
    low = np.floor(position).astype(np.int64)
    high = np.minimum(low + 1, batch.offsets[1:, None] - 1)
    fraction = (position - low)[..., None]
    low_values = values[low].astype(np.float64)
    samples = values[high].astype(np.float64)
    bad = ~(np.isfinite(low_values) & np.isfinite(samples)).all(axis=(1, 2))
    with np.errstate(invalid="ignore", over="ignore"):
        samples -= low_values  # in place: (n_episodes, n_points, d) can be large
        samples *= fraction
        samples += low_values
        samples -= dataset_median(values)
        samples /= column_range(scales, column, n_dims)
    samples[bad] = np.nan
    return samples.reshape(batch.n_episodes, n_points * n_dims)


def _mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finalizer applied elementwise (wrapping uint64 arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * np.uint64(0xBF58476D1CE4E5B9)
    x = x ^ (x >> np.uint64(27))
    x = x * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def content_hash(batch: EpisodeBatch, *, column: str = "action") -> NDArray[np.uint64]:
    """64-bit hash of each episode's exact float32 contents (and length).

    Each value's 32 bits are mixed with its (step-in-episode, dimension) slot through a
    SplitMix64 finalizer and summed per episode modulo 2**64 (``np.add.reduceat``), so the
    hash depends on order and on every bit. ``-0.0`` is treated as ``0.0``. Equal hashes
    are *candidates*; :func:`~calibra_engine.metrics.faults.duplicate_episodes` verifies
    them element by element.

    Parameters
    ----------
    batch : EpisodeBatch
    column : str, default="action"

    Returns
    -------
    ndarray of shape (n_episodes,), uint64
    """
    values = np.ascontiguousarray(column_values(batch, column), dtype=np.float32) + np.float32(0)
    n_dims = values.shape[1]
    bits = values.view(np.uint32)
    slot = batch.step_in_episode.astype(np.uint64) * np.uint64(n_dims) + np.uint64(_GOLDEN)
    per_step = np.zeros(batch.n_steps, dtype=np.uint64)
    for dim in range(n_dims):  # loop over dimensions only: keeps temporaries at (n_steps,)
        key = _mix64(slot + np.uint64(dim))
        per_step += _mix64((bits[:, dim].astype(np.uint64) << np.uint64(32)) ^ key)
    per_episode = np.add.reduceat(per_step, batch.offsets[:-1], dtype=np.uint64)
    return _mix64(per_episode ^ batch.lengths.astype(np.uint64))


def _reduced(points: NDArray[np.float64], n_components: int) -> NDArray[np.float64]:
    """Project rows onto their top principal directions (estimated on <= ~4096 rows)."""
    centred = points - points.mean(axis=0)
    if points.shape[1] <= n_components:
        return centred
    sample = centred[:: max(1, points.shape[0] // 4096)]
    _, directions = np.linalg.eigh(sample.T @ sample)  # ascending eigenvalues
    return centred @ directions[:, ::-1][:, :n_components]


def _query(
    points: NDArray[np.float64],
    *,
    n_neighbors: int,
    n_components: int,
    eps: float = 0.0,
    radius: float = np.inf,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Tree candidates in the reduced space, re-ranked by exact full-space distance."""
    from scipy.spatial import cKDTree

    n_rows = points.shape[0]
    distance = np.full((n_rows, n_neighbors), np.nan)
    position = np.full((n_rows, n_neighbors), -1, dtype=np.int64)
    rows = np.flatnonzero(np.isfinite(points).all(axis=1))
    if rows.size < 2:
        return distance, position
    clean = points[rows]
    n_query = min(n_neighbors + 1, rows.size)
    reduced = _reduced(clean, n_components)
    _, found = cKDTree(reduced).query(
        reduced, k=n_query, eps=eps, distance_upper_bound=radius * (1 + 1e-9), workers=-1
    )
    found = found.reshape(rows.size, n_query)
    missing = (found >= rows.size) | (found == np.arange(rows.size)[:, None])
    found = np.where(missing, 0, found)
    exact = np.full(found.shape, np.inf)
    query_row, slot = np.nonzero(~missing)
    chunk = max(1, (8 << 20) // clean.shape[1])  # ~64 MB of float64 per chunk
    for start in range(0, query_row.size, chunk):  # loop over pair chunks, not episodes
        part = slice(start, start + chunk)
        gap = clean[found[query_row[part], slot[part]]] - clean[query_row[part]]
        exact[query_row[part], slot[part]] = np.sqrt(np.einsum("ij,ij->i", gap, gap))
    exact[exact > radius] = np.inf
    order = np.argsort(exact, axis=1, kind="stable")[:, : min(n_neighbors, n_query)]
    best = np.take_along_axis(exact, order, axis=1)
    found_rows = rows[np.take_along_axis(found, order, axis=1)]
    keep = order.shape[1]
    distance[rows, :keep] = np.where(np.isfinite(best), best, np.nan)
    position[rows, :keep] = np.where(np.isfinite(best), found_rows, -1)
    return distance, position


def nearest_other(
    fingerprints: NDArray[np.float64],
    *,
    n_candidates: int = 8,
    n_components: int = 8,
    eps: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Approximate nearest *other* row of a fingerprint matrix, without an N×N matrix.

    Rows are projected onto their top ``n_components`` principal directions; a
    ``scipy.spatial.cKDTree`` proposes ``n_candidates`` ``(1 + eps)``-approximate
    neighbours per row there, and the closest candidate in the full space wins. The
    distance returned is an exact distance to a real row, never below the true nearest
    distance; it can exceed it when the true neighbour is not proposed (high-dimensional
    fingerprints of unrelated episodes). Near-duplicates, which are close in every
    projection, are found exactly by :func:`neighbors_within`.

    Parameters
    ----------
    fingerprints : ndarray of shape (n_episodes, n_features)
        Rows holding any NaN or inf are skipped.
    n_candidates : int, default=8
    n_components : int, default=8
        Dimensions of the tree's space (k-d trees slow down sharply past ~8).
    eps : float, default=1.0
        Tree approximation factor (scipy ``query(eps=...)``); 0 is exact in the reduced space.

    Returns
    -------
    distance : ndarray of shape (n_episodes,)
        Euclidean distance in the full space; NaN where there is no other finite row.
    position : ndarray of shape (n_episodes,), int64
        Row of that neighbour; -1 where there is none.
    """
    distance, position = _query(
        np.asarray(fingerprints, dtype=np.float64),
        n_neighbors=n_candidates,
        n_components=n_components,
        eps=eps,
    )
    return distance[:, 0], position[:, 0]


def neighbors_within(
    fingerprints: NDArray[np.float64],
    radius: float,
    *,
    max_neighbors: int = 8,
    n_components: int = 8,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Up to ``max_neighbors`` other rows within Euclidean ``radius``, nearest first.

    Exact: a projection never lengthens a distance, so a radius-bounded tree query in the
    reduced space returns every row that can be within ``radius`` (up to the cap), and each
    candidate is checked in the full space. Bounded queries stay fast in any dimension
    because the radius prunes the tree.

    Parameters
    ----------
    fingerprints : ndarray of shape (n_episodes, n_features)
    radius : float
        In fingerprint units.
    max_neighbors : int, default=8
    n_components : int, default=8

    Returns
    -------
    distance : ndarray of shape (n_episodes, max_neighbors)
        Ascending; NaN past the last neighbour found.
    position : ndarray of shape (n_episodes, max_neighbors), int64
        -1 past the last neighbour found.
    """
    return _query(
        np.asarray(fingerprints, dtype=np.float64),
        n_neighbors=max_neighbors,
        n_components=n_components,
        radius=float(radius),
    )
