"""Episode fingerprints: trajectory resamples, and search among them.

A *trajectory fingerprint* resamples every episode at the same number of evenly spaced
positions, so episodes of any length become points in one feature space (near-duplicate
search, novelty, coreset features); :func:`fingerprint_neighbors` finds close points
(exactly in numpy up to 8,192 rows, with a k-d tree above), never an N×N matrix.
Bit-identical episodes are found by :mod:`calibra_engine.metrics.twins`.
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
    "dataset_median",
    "fingerprint_neighbors",
    "trajectory_fingerprint",
]

_LONG_COLUMN = 16_384  # from here the median brackets the middle of each column
_CHUNK_VALUES = 1 << 16  # float64 values per chunk of fingerprint temporaries (512 KB)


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
    finite = bool(np.isfinite(values).all())  # then no row can be NaN: skip the per-row check
    for start in range(0, batch.n_episodes, rows):  # chunks of episodes: cache-sized temporaries
        part = slice(start, start + rows)
        offsets = batch.offsets[start : start + rows + 1]
        _resample(values, offsets, positions, out[part], check=not finite)
        with np.errstate(invalid="ignore", over="ignore"):
            out[part] -= origin
            out[part] /= unit
    return out.reshape(batch.n_episodes, n_points * n_dims)


def _resample(
    values: NDArray,
    offsets: NDArray[np.int64],
    positions: NDArray[np.float64],
    out: NDArray,
    *,
    check: bool = True,
) -> None:
    """Linear interpolation of each episode at ``positions`` (fractions) into ``out`` (e, k, d).

    With ``check``, a row is all NaN when a step it interpolates between is non-finite
    (without, the caller knows every value is finite).
    """
    last = (offsets[1:] - offsets[:-1] - 1).astype(np.float64)
    within = last[:, None] * positions  # step within episode
    below = np.floor(within)
    fraction = (within - below)[..., None]  # independent of where the episode is stored
    low = offsets[:-1, None] + below.astype(np.int64)
    high = np.minimum(low + 1, offsets[1:, None] - 1)
    low_values = values[low].astype(np.float64)
    out[...] = values[high]
    bad = ~(np.isfinite(low_values) & np.isfinite(out)).all(axis=(1, 2)) if check else None
    with np.errstate(invalid="ignore", over="ignore"):
        out -= low_values
        out *= fraction
        out += low_values
    if bad is not None:
        out[bad] = np.nan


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
