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
    else:
        reduced = clean - mean
    tree = cKDTree(reduced) if rows.size >= 2 else None
    return _Space(rows, clean, reduced, tree)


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
    """Column 0 of :func:`_query` (``radius`` inf): the best of the tree's candidates.

    Every candidate's full distance is measured, a chunk of rows at a time (one gather of
    the candidates' rows per chunk); the winner is the first of equal distances in the
    tree's order.
    """
    distance = np.full(n_rows, np.nan)
    position = np.full(n_rows, -1, dtype=np.int64)
    n_clean = space.rows.size
    if space.tree is None or n_candidates == 0:
        return distance, position
    n_query = min(n_candidates + 1, n_clean)
    _, found = _tree_query(space, k=n_query, eps=eps, distance_upper_bound=np.inf)
    found = found.reshape(n_clean, n_query)
    missing = (found >= n_clean) | (found == np.arange(n_clean)[:, None])
    best = np.full(n_clean, np.inf)
    best_at = np.zeros(n_clean, dtype=np.int64)
    rerank = (space.clean, np.where(missing, 0, found), missing, best, best_at)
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


_RERANK_ROWS = 128  # rows re-ranked per chunk: a (128, 9, 224) float64 gather is ~2 MB


def _rerank(
    clean: NDArray[np.float64],
    found: NDArray[np.int64],
    missing: NDArray[np.bool_],
    best: NDArray[np.float64],
    best_at: NDArray[np.int64],
    part: slice,
) -> None:
    """Best full distance (into ``best``, ``best_at``) of the rows ``part`` among their candidates.

    ``found`` holds 0 where ``missing`` (no candidate, or the row itself); the gap of each
    (row, candidate) pair is ``clean[candidate] - clean[row]``, as in :func:`pair_distances`.
    """
    for start in range(part.start or 0, part.stop, _RERANK_ROWS):  # chunks of rows
        stop = min(start + _RERANK_ROWS, part.stop)
        gap = clean[found[start:stop]]  # (rows, candidates, D)
        gap -= clean[start:stop, None, :]
        full = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap))
        full[missing[start:stop]] = np.inf
        pick = np.argmin(full, axis=1)  # the first of equal distances
        rows = np.arange(stop - start)
        best[start:stop] = full[rows, pick]
        best_at[start:stop] = found[start + rows, pick]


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
