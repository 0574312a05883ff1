"""Greedy farthest-point (FPS, farthest-point sampling) permutation kernels.

Kernels here trust their input (finite float64 ``(n, d)`` features, valid ``start`` and
``n_select``); :mod:`calibra_engine.coreset.select` validates and calls them.

* :func:`exact_greedy` is Gonzalez's greedy k-center order with block pruning: points are
  partitioned once into KD-tree leaves of at most ``block_size`` rows, and a new center only
  recomputes distances for blocks (and, inside them, points) that the triangle inequality
  cannot rule out. Same picks as the plain one-point-at-a-time loop, O(n·d) memory.
* :func:`approximate_greedy` picks in rounds: every point whose min-distance is within a factor
  (1 + eps) of the current maximum is a candidate, and a maximal (radius / (1 + eps))-separated
  subset of them is accepted at once (an approximate greedy permutation in the sense of
  Har-Peled & Mendel). Large inputs are first split into KD-tree groups that run independently
  and are merged by pick distance.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

# Relative slack on every pruning bound, so that rounding can never prune a point whose
# distance would have lowered its min-distance (keeps picks identical to the plain loop).
_PRUNE_SLACK = 1e-9


# (1 + eps)-approximate nearest-pick queries: the distance returned is still a real distance to
# a pick, so min-distances stay upper bounds; about 2x faster in 16-D, radius unchanged (±0.01 %).
_QUERY_EPS = 1.0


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
    group_size: int = 100_000,
) -> GreedyPermutation:
    """Approximate greedy order: (1 + eps)-threshold rounds inside KD-tree groups.

    Each group of at most ``group_size`` rows runs :func:`_threshold_rounds`; the group holding
    ``start`` starts there, the others at their point farthest from ``start``. Picks from all
    groups are merged by pick distance (largest first); a group whose picks were all used is
    rerun with twice as many, so the merged prefix is the same as with unlimited picks.
    """
    n = features.shape[0]
    perm, bounds = kd_partition(features, max_leaf_size=group_size)
    groups = [perm[a:b] for a, b in itertools.pairwise(bounds)]
    dist_to_start = np.sqrt(((features - features[start]) ** 2).sum(axis=1))
    quota = [min(g.size, int(np.ceil(1.25 * n_select * g.size / n)) + 1) for g in groups]
    runs: dict[int, tuple[NDArray[np.int64], NDArray[np.float64], float]] = {}
    todo = list(range(len(groups)))
    while todo:
        for g in todo:
            rows = groups[g]
            own = np.flatnonzero(rows == start)
            first = int(own[0]) if own.size else int(dist_to_start[rows].argmax())
            local, pick_dist, rest = _threshold_rounds(
                features[rows], start=first, n_select=quota[g], eps=eps
            )
            pick_dist[0] = np.inf if own.size else dist_to_start[rows[first]]
            runs[g] = (rows[local], pick_dist, rest)
        merged_dist = np.concatenate([runs[g][1] for g in range(len(groups))])
        owner = np.repeat(np.arange(len(groups)), [runs[g][0].size for g in range(len(groups))])
        taken = np.argsort(-merged_dist, kind="stable")[:n_select]
        used = np.bincount(owner[taken], minlength=len(groups))
        todo = [g for g in range(len(groups)) if used[g] == quota[g] < groups[g].size]
        for g in todo:
            quota[g] = min(groups[g].size, 2 * quota[g])
    merged_rows = np.concatenate([runs[g][0] for g in range(len(groups))])
    ranked = np.argsort(-merged_dist, kind="stable")
    next_dist = np.append(merged_dist[ranked[1:]], max(r[2] for r in runs.values()))
    radius = np.minimum.accumulate((1.0 + eps) * next_dist[:n_select])
    return GreedyPermutation(order=merged_rows[ranked[:n_select]], radius=radius)


def _threshold_rounds(
    features: NDArray[np.float64], *, start: int, n_select: int, eps: float
) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    """Pick ``n_select`` rows of one group in (1 + eps)-threshold rounds.

    Returns the picked rows (local indices), each pick's distance to the earlier picks (the
    first is inf) and an upper bound on the covering radius after the last pick. Min-distances
    are kept as upper bounds and refreshed against a KD-tree of the picks only when a point
    enters the candidate band, so most points are queried a few times in all.
    """
    stale_sq = ((features - features[start]) ** 2).sum(axis=1)
    stale_sq[start] = -1.0  # -1 marks a pick
    picks, dists = [np.array([start])], [np.array([np.inf])]
    n_picked, factor_sq = 1, (1.0 + eps) ** 2
    tree, tree_size = None, 0
    while n_picked < n_select:
        top_sq = float(stale_sq.max())
        if top_sq <= 0.0:  # only duplicates of picks remain: take them in index order
            rest = np.flatnonzero(stale_sq >= 0.0)[: n_select - n_picked]
            picks.append(rest)
            dists.append(np.zeros(rest.size))
            n_picked += rest.size
            break
        band = np.flatnonzero(stale_sq >= top_sq / factor_sq)
        if n_picked > 1:
            if tree_size != n_picked:
                tree, tree_size = cKDTree(features[np.concatenate(picks)]), n_picked
            nearest, _ = tree.query(
                features[band],
                k=1,
                eps=_QUERY_EPS,
                distance_upper_bound=np.sqrt(top_sq) * 1.001,
                workers=-1,
            )
            stale_sq[band] = np.minimum(stale_sq[band], nearest**2)
        band = band[stale_sq[band] >= top_sq / factor_sq]
        if band.size == 0:
            continue
        band = band[np.argsort(-stale_sq[band], kind="stable")]
        chosen = _separated_subset(
            features,
            stale_sq,
            band,
            radius=np.sqrt(top_sq) / (1.0 + eps),
            limit=n_select - n_picked,
        )
        picks.append(chosen)
        dists.append(np.sqrt(stale_sq[chosen]))
        stale_sq[chosen] = -1.0
        n_picked += chosen.size
    return np.concatenate(picks), np.concatenate(dists), float(np.sqrt(max(stale_sq.max(), 0.0)))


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
