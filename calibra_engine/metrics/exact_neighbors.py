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
_PAIR_VALUES = 1 << 23  # float64 values per chunk of pair differences: 64 MB
_FULL_MAX_ROWS = 512  # up to here the bounds come from the full rows (n² F <= 512 n F)
_N_COMPONENTS = 32  # projection width (fewer surviving pairs than 16 or 24)
_SLACK = 1e-5  # relative margin for float32 rounding of the projected squared distances


def pair_distances(
    rows: NDArray[np.float64], first: NDArray[np.int64], second: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Euclidean distance between ``rows[first]`` and ``rows[second]``, in ~64 MB chunks.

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


def _candidate_pairs(
    reduced: NDArray[np.float64], clean: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every pair (i, j != i) whose projected distance can reach i's nearest or ``radius``.

    Per block of rows, ``score[i, j] = |r_j|² (1 - slack) - 2 r_i·r_j`` in float32 (the
    row-constant ``|r_i|²`` moves to the threshold), so ``score + |r_i|² (1 - slack)`` is
    below the projected squared distance by more than float32 rounding (relative slack
    1e-5, against ~1e-7 of rounding).
    """
    n_rows = reduced.shape[0]
    norms = np.einsum("ij,ij->i", reduced, reduced)
    scaled = (norms * (1 - _SLACK)).astype(np.float32)
    points = reduced.astype(np.float32)
    twice = (-2.0 * reduced.T).astype(np.float32)
    block = max(1, _BLOCK_VALUES // n_rows)
    firsts, seconds = [], []
    for start in range(0, n_rows, block):  # loop over row blocks, not rows
        rows = np.arange(start, min(start + block, n_rows))
        score = points[rows] @ twice
        score += scaled[None, :]
        score[np.arange(rows.size), rows] = np.inf
        projected = np.argmin(score, axis=1)
        bound = pair_distances(clean, rows, projected) ** 2  # distance to a real row
        if radius > 0:
            np.maximum(bound, radius * radius, out=bound)
        threshold = (bound - norms[rows] * (1 - _SLACK)).astype(np.float32)
        flat = np.flatnonzero(score <= threshold[:, None])
        firsts.append(rows[flat // n_rows])
        seconds.append(flat % n_rows)
    return np.concatenate(firsts), np.concatenate(seconds)


def exact_neighbors(
    clean: NDArray[np.float64], *, radius: float, n_within: int, sample_rows: int = 1024
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Exact nearest other row, and the ``n_within`` nearest rows within ``radius``.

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
        first, second = _candidate_pairs(reduced, clean, radius if n_within else 0.0)
    distance = pair_distances(clean, first, second)
    order = np.lexsort((second, distance, first))  # per row: nearest first, then lower row
    first, second, distance = first[order], second[order], distance[order]
    starts = np.flatnonzero(np.r_[True, first[1:] != first[:-1]])
    nearest[first[starts]] = distance[starts]
    nearest_at[first[starts]] = second[starts]
    rank = np.arange(first.size) - np.repeat(starts, np.diff(np.r_[starts, first.size]))
    keep = (distance <= radius) & (rank < n_within)
    within[first[keep], rank[keep]] = distance[keep]
    within_at[first[keep], rank[keep]] = second[keep]
    return nearest, nearest_at, within, within_at
