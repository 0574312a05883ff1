"""k-d tree search among fingerprint rows: a PCA projection, a cKDTree, exact re-ranking.

Used by :func:`~calibra_engine.metrics.fingerprint.fingerprint_neighbors`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from calibra_engine.background import SideBySide
from calibra_engine.blas_threads import one_blas_thread
from calibra_engine.metrics.exact_neighbors import pair_distances

_SPLIT_ROWS = 4096  # from here the re-ranking runs in two halves, one per core


def _principal_directions(sample: NDArray[np.float64], n_components: int) -> NDArray[np.float64]:
    """Top right-singular vectors of ``sample`` (m, D) as columns (D, n_components)."""
    with one_blas_thread():  # a small eigh: OpenBLAS threads only spin (0.9 s at 1M x 7-D)
        return _top_directions(sample, n_components)


def _top_directions(sample: NDArray[np.float64], n_components: int) -> NDArray[np.float64]:
    if sample.shape[0] >= sample.shape[1]:
        _, vectors = np.linalg.eigh(sample.T @ sample)  # ascending eigenvalues
        return vectors[:, ::-1][:, :n_components]
    values, vectors = np.linalg.eigh(sample @ sample.T)  # fewer rows: the Gram matrix
    values, vectors = values[::-1][:n_components], vectors[:, ::-1][:, :n_components]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(values > 1e-12 * max(values[0], 1e-300), 1.0 / np.sqrt(values), 0.0)
    return (sample.T @ vectors) * scale


class _Space(NamedTuple):
    rows: NDArray[np.int64]  # positions of the finite fingerprint rows
    clean: NDArray[np.float64]  # those rows
    reduced: NDArray[np.float64]  # their PCA projection
    tree: Any  # scipy.spatial.cKDTree over ``reduced``
    stretch: float = 1.0  # bound on |projected gap| / |gap| (1 + rounding of the directions)


def _space(points: NDArray[np.float64], n_components: int) -> _Space:
    from scipy.spatial import cKDTree

    finite = np.isfinite(points).all(axis=1)
    rows = np.flatnonzero(finite)
    clean = points if finite.all() else points[rows]  # no copy in the common case
    mean = clean.mean(axis=0) if rows.size else np.zeros(clean.shape[1])
    if clean.shape[1] > n_components and rows.size:
        sample = clean[:: max(1, rows.size // 512)] - mean  # <= ~1024 rows estimate the axes
        directions = _principal_directions(sample, n_components)
        reduced = clean @ directions - mean @ directions
        off = directions.T @ directions - np.eye(directions.shape[1])
        stretch = float(np.sqrt(1.0 + np.sqrt(np.square(off).sum())))  # σ_max² ≤ 1 + ‖off‖_F
    else:
        reduced, stretch = clean - mean, 1.0
    tree = cKDTree(reduced) if rows.size >= 2 else None
    return _Space(rows, clean, reduced, tree, stretch)


def _tree_query(space: _Space, **options: Any) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``space.tree.query(space.reduced, **options)``, the rows asked in the tree's leaf order.

    Consecutive queries then walk the same nodes (cache-warm): 1.8 -> 1.1 s for 100,000
    rows, with the same answer for every row (each query is independent of the others).
    """
    order = space.tree.indices  # the query for row order[i] is answer i
    distance, found = space.tree.query(space.reduced[order], workers=-1, **options)
    answer_of_row = np.empty_like(order)
    answer_of_row[order] = np.arange(order.size)
    return distance[answer_of_row], found[answer_of_row]


def _nearest(
    space: _Space, n_rows: int, *, n_candidates: int, eps: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Column 0 of :func:`_query` (``radius`` inf), measuring only candidates that can win.

    The tree's projected distance of a candidate is a lower bound of its full distance
    (divided by ``space.stretch``, less a rounding margin); candidates are visited in the
    tree's order and one whose bound exceeds the best full distance so far is skipped, as
    it could neither beat nor tie-break it: the same winner and distance as ranking all
    ``n_candidates`` (the first of equal distances), for a fraction of the row gathers.
    """
    distance = np.full(n_rows, np.nan)
    position = np.full(n_rows, -1, dtype=np.int64)
    n_clean = space.rows.size
    if space.tree is None or n_candidates == 0:
        return distance, position
    n_query = min(n_candidates + 1, n_clean)
    projected, found = _tree_query(space, k=n_query, eps=eps, distance_upper_bound=np.inf)
    found = found.reshape(n_clean, n_query)
    missing = (found >= n_clean) | (found == np.arange(n_clean)[:, None])
    norms = np.sqrt(np.einsum("ij,ij->i", space.reduced, space.reduced))
    margin = 1e-9 * (float(norms.max()) + 1.0)  # rounding of the projected coordinates
    bound = projected.reshape(n_clean, n_query) / (space.stretch * (1 + 1e-9)) - margin
    best = np.full(n_clean, np.inf)
    best_at = np.zeros(n_clean, dtype=np.int64)
    rerank = (space.clean, found, missing, bound, best, best_at)
    if n_clean < _SPLIT_ROWS:
        _rerank(*rerank, slice(0, n_clean))
    else:  # rows are independent: two halves side by side (the row gathers release the GIL)
        middle = n_clean // 2
        with SideBySide() as side:
            side.start(_rerank, *rerank, slice(0, middle))
            _rerank(*rerank, slice(middle, n_clean))
    finite = np.isfinite(best)
    distance[space.rows] = np.where(finite, best, np.nan)
    position[space.rows] = np.where(finite, space.rows[best_at], -1)
    return distance, position


def _rerank(
    clean: NDArray[np.float64],
    found: NDArray[np.int64],
    missing: NDArray[np.bool_],
    bound: NDArray[np.float64],
    best: NDArray[np.float64],
    best_at: NDArray[np.int64],
    part: slice,
) -> None:
    """Best full distance (into ``best``, ``best_at``) of the rows ``part`` among their candidates."""
    first = part.start or 0
    for column in range(found.shape[1]):  # loop over candidate ranks (<= 9), not rows
        rows = first + np.flatnonzero(~missing[part, column] & (bound[part, column] <= best[part]))
        full = pair_distances(clean, rows, found[rows, column])
        better = full < best[rows]  # strictly: on a tie the earlier candidate stays
        best[rows[better]] = full[better]
        best_at[rows[better]] = found[rows[better], column]


def _query(
    space: _Space, n_rows: int, *, n_neighbors: int, eps: float = 0.0, radius: float = np.inf
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Tree candidates in the reduced space, re-ranked by exact full-space distance."""
    distance = np.full((n_rows, n_neighbors), np.nan)
    position = np.full((n_rows, n_neighbors), -1, dtype=np.int64)
    n_clean = space.rows.size
    if space.tree is None or n_neighbors == 0:
        return distance, position
    n_query = min(n_neighbors + 1, n_clean)
    _, found = _tree_query(space, k=n_query, eps=eps, distance_upper_bound=radius * (1 + 1e-9))
    found = found.reshape(n_clean, n_query)
    missing = (found >= n_clean) | (found == np.arange(n_clean)[:, None])
    found[missing] = 0
    exact = np.full(found.shape, np.inf)
    query_row, slot = np.nonzero(~missing)
    exact[query_row, slot] = pair_distances(space.clean, query_row, found[query_row, slot])
    exact[exact > radius] = np.inf
    order = np.argsort(exact, axis=1, kind="stable")[:, : min(n_neighbors, n_query)]
    best = np.take_along_axis(exact, order, axis=1)
    found_rows = space.rows[np.take_along_axis(found, order, axis=1)]
    keep = order.shape[1]
    distance[space.rows, :keep] = np.where(np.isfinite(best), best, np.nan)
    position[space.rows, :keep] = np.where(np.isfinite(best), found_rows, -1)
    return distance, position
