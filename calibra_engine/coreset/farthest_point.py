"""Greedy farthest-point (FPS, farthest-point sampling) permutation kernels.

Kernels here trust their input (finite float64 ``(n, d)`` features, valid ``start`` and
``n_select``); :mod:`calibra_engine.coreset.select` validates and calls them.

* :func:`exact_greedy` is Gonzalez's greedy k-center order with block pruning: points are
  partitioned once into KD-tree leaves of at most ``block_size`` rows, and a new center only
  recomputes distances for blocks (and, inside them, points) that the triangle inequality
  cannot rule out. Same picks as the plain one-point-at-a-time loop, O(n·d) memory.
* :func:`approximate_greedy` picks in rounds with one global threshold: every point whose
  min-distance is within a factor (1 + eps) of the current maximum is a candidate, and a
  maximal (radius / (1 + eps))-separated subset of them is accepted at once (an approximate
  greedy permutation in the sense of Har-Peled & Mendel). No groups, quotas or reruns: each
  round's picks follow the previous round's, so every prefix is a valid order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

# Relative slack on every pruning bound, so that rounding can never prune a point whose
# distance would have lowered its min-distance (keeps picks identical to the plain loop).
_PRUNE_SLACK = 1e-9


# (1 + eps)-approximate nearest-pick queries: the distance returned is still a real distance to
# a pick, so min-distances stay upper bounds. Measured (benchmarks/bench_coreset.py, clustered
# 16-D, 30 % kept): CPU time at 500k 24 s (eps 1), 12 s (2), 9.4 s (3), 7.5 s (5); radius over
# exact at 100k 1.005, 1.011, 1.016, 1.025. 3 keeps a wide margin under the 1.10 budget.
_QUERY_EPS = 3.0

# Most candidates examined in one round: bounds the pair search of _separated_subset to
# band_cap²/2 pairs however dense the data (clustered 16-D 500k: bands of up to ~28k rows).
_BAND_CAP = 8192


@dataclass(frozen=True)
class GreedyPermutation:
    """A greedy farthest-point order and its covering radius after each pick.

    Attributes
    ----------
    order : ndarray of int64, shape (k,)
        Row indices into the features, distinct; ``order[:K]`` is the coreset of size K.
    radius : ndarray of float64, shape (k,)
        ``radius[i]`` is the k-center covering radius (max over all points of the Euclidean
        distance to the nearest of ``order[:i+1]``), in feature units; non-increasing. Exact
        for :func:`exact_greedy`; an upper bound for :func:`approximate_greedy`.
    """

    order: NDArray[np.int64]
    radius: NDArray[np.float64]


def kd_partition(
    features: NDArray[np.float64], *, max_leaf_size: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Split rows into balanced KD-tree leaves (median split on the widest dimension).

    Returns
    -------
    perm : ndarray of int64, shape (n,)
        Rows reordered so that each leaf is contiguous.
    bounds : ndarray of int64, shape (n_leaves + 1,)
        Leaf ``i`` is ``perm[bounds[i]:bounds[i+1]]``; every leaf has at most ``max_leaf_size``
        rows, and ``n_leaves`` is a power of two.
    """
    n = features.shape[0]
    n_levels = max(0, int(np.ceil(np.log2(max(n, 1) / max_leaf_size))))
    perm = np.arange(n, dtype=np.int64)
    bounds = np.array([0, n], dtype=np.int64)
    for _ in range(n_levels):
        starts, lengths = bounds[:-1], np.diff(bounds)
        rows = features[perm]
        spread = np.maximum.reduceat(rows, starts, axis=0) - np.minimum.reduceat(rows, starts, 0)
        leaf = np.repeat(np.arange(starts.size), lengths)
        key = rows[np.arange(n), spread.argmax(axis=1)[leaf]]
        perm = perm[np.lexsort((key, leaf))]
        bounds = np.sort(np.concatenate([bounds, starts + lengths // 2]))
    return perm, bounds


def exact_greedy(
    features: NDArray[np.float64], *, start: int, n_select: int, block_size: int = 64
) -> GreedyPermutation:
    """Exact greedy farthest-point order, pruned by blocks and the triangle inequality.

    For a new center p, block b (centroid c_b, radius R_b) can hold a point whose min-distance
    drops only if ``d(p, c_b) - R_b < sqrt(max min-distance in b)``; inside it, point x only if
    ``|d(x, c_b) - d(p, c_b)| < sqrt(min-distance of x)``. Surviving points get the same
    ``((x - p)**2).sum()`` as the plain loop, so ties aside the order is identical.
    """
    n, d = features.shape
    perm, bounds = kd_partition(features, max_leaf_size=block_size)
    lengths = np.diff(bounds)
    n_blocks, width = lengths.size, int(lengths.max())
    slot = np.repeat(np.arange(n_blocks) * width, lengths) + (
        np.arange(n) - np.repeat(bounds[:-1], lengths)
    )
    row_of_slot = np.full(n_blocks * width, -1, dtype=np.int64)
    row_of_slot[slot] = perm
    centroid = np.add.reduceat(features[perm], bounds[:-1], axis=0) / lengths[:, None]
    flat = np.empty((n_blocks * width, d))
    flat[slot] = features[perm]
    is_pad = row_of_slot < 0
    flat[is_pad] = centroid[np.flatnonzero(is_pad) // width]  # padding sits on the centroid
    blocks = flat.reshape(n_blocks, width, d)
    to_centroid = np.sqrt(((blocks - centroid[:, None, :]) ** 2).sum(axis=-1))
    block_radius = to_centroid.max(axis=1)
    # Squared min-distance per slot; -1 marks padding and already selected points.
    min_sq = np.full((n_blocks, width), np.inf)
    min_sq.reshape(-1)[is_pad] = -1.0
    block_max_sq = np.full(n_blocks, np.inf)
    slot_of_row = np.empty(n, dtype=np.int64)
    slot_of_row[perm] = slot
    order = np.empty(n_select, dtype=np.int64)
    radius = np.empty(n_select)
    pick = int(slot_of_row[start])
    for i in range(n_select):
        pick_block, pick_col = divmod(pick, width)
        order[i] = row_of_slot[pick]
        point = blocks[pick_block, pick_col]
        min_sq[pick_block, pick_col] = -1.0
        _update_blocks(flat, point, centroid, block_radius, to_centroid, min_sq, block_max_sq)
        best = int(block_max_sq.argmax())
        radius[i] = np.sqrt(max(block_max_sq[best], 0.0))
        pick = best * width + int(min_sq[best].argmax())
    return GreedyPermutation(order=order, radius=radius)


def _update_blocks(
    flat: NDArray[np.float64],
    point: NDArray[np.float64],
    centroid: NDArray[np.float64],
    block_radius: NDArray[np.float64],
    to_centroid: NDArray[np.float64],
    min_sq: NDArray[np.float64],
    block_max_sq: NDArray[np.float64],
) -> None:
    """Lower min-distances (in place) for the points a new center ``point`` can reach."""
    width = min_sq.shape[1]
    point_to_centroid = np.sqrt(((centroid - point) ** 2).sum(axis=1))
    slack = _PRUNE_SLACK * (point_to_centroid + block_radius)
    lower = np.maximum(point_to_centroid - block_radius - slack, 0.0)
    near = np.flatnonzero(lower * lower < block_max_sq)
    near_min_sq = min_sq[near]
    gap = np.abs(to_centroid[near] - point_to_centroid[near, None]) - slack[near, None]
    np.maximum(gap, 0.0, out=gap)
    rows, cols = np.nonzero(gap * gap < near_min_sq)
    dist_sq = ((flat[near[rows] * width + cols] - point) ** 2).sum(axis=-1)
    near_min_sq[rows, cols] = np.minimum(near_min_sq[rows, cols], dist_sq)
    min_sq[near] = near_min_sq
    block_max_sq[near] = near_min_sq.max(axis=1)


def approximate_greedy(
    features: NDArray[np.float64],
    *,
    start: int,
    n_select: int,
    eps: float = 0.05,
    band_cap: int = _BAND_CAP,
) -> GreedyPermutation:
    """Approximate greedy order: global (1 + eps)-threshold rounds on a spatially ordered copy.

    One threshold is shared by all points (no groups, quotas or merges): a round takes every
    point whose min-distance may be ≥ R / (1 + eps), R being the largest min-distance bound,
    and accepts a maximal (R / (1 + eps))-separated subset of them (:func:`_threshold_rounds`).
    The rows are first put in KD-tree leaf order so that the nearest-pick queries of a round
    touch nearby rows together (queries ~30 % less time at 500k in one measurement); the copy is
    ``(n, d)`` float64, so memory stays O(n·d).
    """
    perm = cKDTree(features, leafsize=64, balanced_tree=False, compact_nodes=False).indices
    perm = np.asarray(perm, dtype=np.int64)
    position = np.empty_like(perm)
    position[perm] = np.arange(perm.size)
    local = _threshold_rounds(
        features[perm], start=int(position[start]), n_select=n_select, eps=eps, band_cap=band_cap
    )
    return GreedyPermutation(order=perm[local.order], radius=local.radius)


def _threshold_rounds(
    features: NDArray[np.float64], *, start: int, n_select: int, eps: float, band_cap: int
) -> GreedyPermutation:
    """Pick ``n_select`` rows in (1 + eps)-threshold rounds; radius bounds from ``stale_sq``.

    ``stale_sq[x]`` is always the squared distance from x to some pick, so an upper bound on
    its min-distance; it is refreshed against a KD-tree of the picks only when x enters the
    band, with the query cut off at the band floor (a point with no pick below the floor stays
    a candidate). The largest ``stale_sq`` at a round's start bounds the covering radius for
    every pick of that round; the bound after the last pick is the final largest ``stale_sq``.
    """
    stale_sq = ((features - features[start]) ** 2).sum(axis=1)
    stale_sq[start] = -1.0  # -1 marks a pick
    picks, bound_sq = [np.array([start])], []  # bound_sq[j]: radius² bound before pick j + 1
    n_picked, factor_sq = 1, (1.0 + eps) ** 2
    tree, tree_size = None, 0
    while n_picked < n_select:
        top_sq = float(stale_sq.max())
        if top_sq <= 0.0:  # only duplicates of picks remain: take them in index order
            rest = np.flatnonzero(stale_sq >= 0.0)[: n_select - n_picked]
            picks.append(rest)
            bound_sq.append(np.zeros(rest.size))
            n_picked += rest.size
            break
        floor_sq = top_sq / factor_sq
        band = np.flatnonzero(stale_sq >= floor_sq)
        if n_picked > 1:
            if tree_size != n_picked:
                tree, tree_size = cKDTree(features[np.concatenate(picks)]), n_picked
            nearest, _ = tree.query(
                features[band],
                k=1,
                eps=_QUERY_EPS,
                distance_upper_bound=np.sqrt(floor_sq),
                workers=-1,
            )
            stale_sq[band] = np.minimum(stale_sq[band], nearest**2)
            band = band[stale_sq[band] >= floor_sq]
        if band.size == 0:
            continue
        band = band[np.argsort(-stale_sq[band], kind="stable")][:band_cap]
        chosen = _separated_subset(
            features, stale_sq, band, radius=np.sqrt(floor_sq), limit=n_select - n_picked
        )
        picks.append(chosen)
        bound_sq.append(np.full(chosen.size, top_sq))
        stale_sq[chosen] = -1.0
        n_picked += chosen.size
    bound_sq.append(np.array([max(float(stale_sq.max()), 0.0)]))
    radius = np.sqrt(np.concatenate(bound_sq))
    return GreedyPermutation(order=np.concatenate(picks), radius=radius)


def _separated_subset(
    features: NDArray[np.float64],
    stale_sq: NDArray[np.float64],
    band: NDArray[np.int64],
    *,
    radius: float,
    limit: int,
) -> NDArray[np.int64]:
    """Greedy maximal subset of ``band`` (in its order) with pairwise distance ≥ ``radius``.

    Lowers ``stale_sq`` of the rejected band points to their distance to a chosen neighbour.
    """
    pairs = cKDTree(features[band]).query_pairs(radius, output_type="ndarray")
    source = np.concatenate([pairs[:, 0], pairs[:, 1]])
    target = np.concatenate([pairs[:, 1], pairs[:, 0]])
    by_source = np.argsort(source, kind="stable")
    target = target[by_source]
    indptr = np.searchsorted(source[by_source], np.arange(band.size + 1)).tolist()
    is_blocked = np.zeros(band.size, dtype=bool)
    chosen: list[int] = []
    for u in range(band.size):  # sequential by nature; O(band size) cheap steps
        if is_blocked[u]:
            continue
        chosen.append(u)
        if len(chosen) == limit:
            break
        is_blocked[target[indptr[u] : indptr[u + 1]]] = True
    is_chosen = np.zeros(band.size, dtype=bool)
    is_chosen[chosen] = True
    a, b = pairs[:, 0], pairs[:, 1]
    lowered = np.concatenate([b[is_chosen[a] & ~is_chosen[b]], a[is_chosen[b] & ~is_chosen[a]]])
    near = np.concatenate([a[is_chosen[a] & ~is_chosen[b]], b[is_chosen[b] & ~is_chosen[a]]])
    dist_sq = ((features[band[lowered]] - features[band[near]]) ** 2).sum(axis=1)
    np.minimum.at(stale_sq, band[lowered], dist_sq)
    return band[np.asarray(chosen, dtype=np.int64)]
