"""Exact nearest neighbours and radius neighbours of a few thousand rows, in numpy alone.

The rows are first compared in a fixed-size orthonormal projection (their top principal
directions): an orthonormal projection never lengthens a distance, so a projected distance
is a lower bound of the full one. For every row, the full distances are computed only for
the rows whose lower bound does not already rule them out (below the distance to the
projected nearest row, or within the radius). The result is the exact nearest other row and
the exact rows within the radius, with the distances computed in the full space exactly as
:func:`~calibra_engine.metrics.fingerprint.fingerprint_neighbors` computes them (a
difference, then a sum of squares), in O(n² k) for the projection plus the pairs that
survive it; memory stays at a few blocks of ~8 MB whatever n and the width.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibra_engine.blas_threads import one_blas_thread

__all__ = ["EXACT_MAX_ROWS", "exact_neighbors", "pair_distances"]

EXACT_MAX_ROWS = 8192  # above this, the O(n²) projection costs more than a k-d tree
_BLOCK_VALUES = 1 << 20  # float64 values per (rows x rows) block: 8 MB
_PAIR_VALUES = 1 << 16  # float64 values per chunk of pair differences: 512 KB, cache-sized
_FULL_MAX_ROWS = 512  # up to here the bounds come from the full rows (n² F <= 512 n F)
_N_COMPONENTS = 32  # projection width (fewer surviving pairs than 16 or 24)
_MAX_PAIRS_PER_ROW = 512  # past this the search gives up (degenerate data: use the tree)
_SLACK = {np.float32: 1e-5, np.float64: 1e-9}  # relative margins for the score's rounding


def pair_distances(
    rows: NDArray[np.float64], first: NDArray[np.int64], second: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Euclidean distance between ``rows[first]`` and ``rows[second]``, in cache-sized chunks.

    Parameters
    ----------
    rows : ndarray of shape (n_rows, n_features)
    first, second : ndarray of shape (n_pairs,), int64

    Returns
    -------
    ndarray of shape (n_pairs,)
    """
    out = np.empty(first.size)
    chunk = max(1, _PAIR_VALUES // max(rows.shape[1], 1))
    for start in range(0, first.size, chunk):  # loop over pair chunks, not rows
        part = slice(start, start + chunk)
        gap = rows[second[part]] - rows[first[part]]
        out[part] = np.sqrt(np.einsum("ij,ij->i", gap, gap))
    return out


def _orthonormal_projection(rows: NDArray[np.float64], sample_rows: int) -> NDArray[np.float64]:
    """Rows (centred) on an orthonormal basis of their top principal directions, (n, k)."""
    from calibra_engine.metrics.tree_search import _principal_directions

    mean = rows.mean(axis=0)
    if rows.shape[1] <= _N_COMPONENTS:
        return rows - mean
    sample = rows[:: max(1, rows.shape[0] // sample_rows)] - mean
    basis, _ = np.linalg.qr(_principal_directions(sample, _N_COMPONENTS))
    return rows @ basis - mean @ basis


def _nearest_pairs(
    reduced: NDArray[np.float64], clean: NDArray[np.float64], radius: float, n_keep: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]] | None:
    """Each row's ``n_keep`` nearest other rows among those that can be its nearest or
    within ``radius``: (row, other, full distance), rows ascending, nearest first; None
    when a block of rows averages more than 512 candidates per row.

    Candidates: every pair (i, j != i) whose projected distance can reach i's nearest or
    ``radius``. Per block of rows, ``score[i, j] = |r_j|² (1 - slack) - 2 r_i·r_j`` (float32
    for a projection, the rows' float64 otherwise; the row-constant ``|r_i|²`` moves to
    the threshold), so ``score + |r_i|² (1 - slack)`` is below the projected squared
    distance by more than rounding (relative slack 1e-5 against ~1e-7 in float32, 1e-9
    against ~F·1e-16 for float64 rows). A block's candidates are measured
    and cut to ``n_keep`` per row before the next block, so memory stays at one block's
    pairs (at most 2^20) even when thousands of rows lie within ``radius`` of each other.
    """
    n_rows = reduced.shape[0]
    norms = np.einsum("ij,ij->i", reduced, reduced)
    # a projection (n x 32) is scored in float32; full rows (n <= 512) as they are, no copy
    dtype = np.float32 if reduced.shape[1] <= _N_COMPONENTS else np.float64
    slack = _SLACK[dtype]  # float64 rows (uncentred): ~F·1e-16 of rounding, F up to ~1e6
    scaled = (norms * (1 - slack)).astype(dtype)
    points = reduced.astype(dtype, copy=False)
    block = max(1, _BLOCK_VALUES // n_rows)
    firsts, seconds, distances = [], [], []
    for start in range(0, n_rows, block):  # loop over row blocks, not rows
        rows = np.arange(start, min(start + block, n_rows))
        score = points[rows] @ points.T
        score *= -2.0
        score += scaled[None, :]
        score[np.arange(rows.size), rows] = np.inf
        projected = np.argmin(score, axis=1)
        bound = pair_distances(clean, rows, projected) ** 2  # distance to a real row
        if radius > 0:
            np.maximum(bound, radius * radius, out=bound)
        threshold = (bound - norms[rows] * (1 - slack)).astype(dtype)
        flat = np.flatnonzero(score <= threshold[:, None])
        if flat.size > _MAX_PAIRS_PER_ROW * rows.size:  # the bounds rule out too little
            return None
        first, second = rows[flat // n_rows], flat % n_rows
        distance = pair_distances(clean, first, second)
        order = np.lexsort((second, distance, first))  # per row: nearest first, lower row
        first, second, distance = first[order], second[order], distance[order]
        kept = _rank_in_row(first) < n_keep
        firsts.append(first[kept])
        seconds.append(second[kept])
        distances.append(distance[kept])
    return np.concatenate(firsts), np.concatenate(seconds), np.concatenate(distances)


def _rank_in_row(first: NDArray[np.int64]) -> NDArray[np.int64]:
    """Position of each entry within its run of equal ``first`` (sorted), from 0."""
    starts = np.flatnonzero(np.r_[True, first[1:] != first[:-1]])
    return np.arange(first.size) - np.repeat(starts, np.diff(np.r_[starts, first.size]))


def exact_neighbors(
    clean: NDArray[np.float64], *, radius: float, n_within: int, sample_rows: int = 1024
) -> tuple[NDArray, NDArray, NDArray, NDArray] | None:
    """Exact nearest other row, and the ``n_within`` nearest rows within ``radius``.

    None when the projected bounds leave more than 512 candidate pairs per row in some block
    of rows (thousands of rows nearly on top of each other, or no low-dimensional
    structure): measuring them all would cost O(n² F), so the caller uses another search.

    Parameters
    ----------
    clean : ndarray of shape (n_rows, n_features)
        Finite rows.
    radius : float
        Inclusive search radius (0 or less: none); same units as ``clean``.
    n_within : int
        Cap on the rows returned within ``radius``, nearest first (ties: lower row).
    sample_rows : int, default=1024
        Rows (evenly strided) that estimate the principal directions of the projection.

    Returns
    -------
    nearest_distance : ndarray of shape (n_rows,)
        NaN when ``n_rows`` < 2.
    nearest_position : ndarray of shape (n_rows,), int64
        Lowest row at that distance; -1 when none.
    within_distance : ndarray of shape (n_rows, n_within)
        Ascending; NaN past the last row within ``radius``.
    within_position : ndarray of shape (n_rows, n_within), int64
        -1 past the last one.
    """
    n_rows = clean.shape[0]
    nearest = np.full(n_rows, np.nan)
    nearest_at = np.full(n_rows, -1, dtype=np.int64)
    within = np.full((n_rows, n_within), np.nan)
    within_at = np.full((n_rows, n_within), -1, dtype=np.int64)
    if n_rows < 2:
        return nearest, nearest_at, within, within_at
    with one_blas_thread():  # small products: OpenBLAS threads only spin (2-3x slower)
        reduced = clean if n_rows <= _FULL_MAX_ROWS else _orthonormal_projection(clean, sample_rows)
        found = _nearest_pairs(reduced, clean, radius if n_within else 0.0, max(n_within, 1))
    if found is None:
        return None
    first, second, distance = found
    rank = _rank_in_row(first)
    nearest[first[rank == 0]] = distance[rank == 0]
    nearest_at[first[rank == 0]] = second[rank == 0]
    keep = (distance <= radius) & (rank < n_within)
    within[first[keep], rank[keep]] = distance[keep]
    within_at[first[keep], rank[keep]] = second[keep]
    return nearest, nearest_at, within, within_at
