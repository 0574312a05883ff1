"""Baseline coreset orders (herding, facility location) as kernels on validated features.

Kernels trust their input; :mod:`calibra_engine.coreset.select` validates and calls them.
"""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.spatial import cKDTree


def herding(features: NDArray[np.float64], *, n_select: int) -> NDArray[np.int64]:
    """Greedy mean matching: each pick brings the selection mean closest to the feature mean.

    Pick t+1 minimises ``||(t+1)·mean - sum(selected) - x||²``, i.e. ``||x||² - 2 x·target``
    with ``target = (t+1)·mean - sum(selected)``: one matrix-vector product per pick.
    """
    mean = features.mean(axis=0)
    sq_norm = np.einsum("ij,ij->i", features, features)
    is_free = np.ones(features.shape[0], dtype=bool)
    total = np.zeros(features.shape[1])
    order = np.empty(n_select, dtype=np.int64)
    for t in range(n_select):
        cost = sq_norm - 2.0 * (features @ ((t + 1) * mean - total))
        cost[~is_free] = np.inf
        pick = int(cost.argmin())
        order[t] = pick
        is_free[pick] = False
        total += features[pick]
    return order


def knn_similarity(features: NDArray[np.float64], *, n_neighbors: int) -> sparse.csr_matrix:
    """Sparse similarity ``exp(-d²/σ²)`` over each row's ``n_neighbors`` nearest rows (self too).

    Row i holds ``sim(i, j)`` for the neighbours j of i; σ is the median distance to the
    ``n_neighbors``-th neighbour (a scale-free bandwidth; 1.0 when that median is 0).
    """
    n = features.shape[0]
    n_query = min(n_neighbors + 1, n)
    dist, idx = cKDTree(features).query(features, k=n_query, workers=-1)
    dist, idx = dist.reshape(n, n_query), idx.reshape(n, n_query)
    sigma = float(np.median(dist[:, -1])) or 1.0
    sim = np.exp(-((dist / sigma) ** 2))
    graph = sparse.csr_matrix(
        (sim.ravel(), (np.repeat(np.arange(n), n_query), idx.ravel())), (n, n)
    )
    graph.sum_duplicates()  # duplicate rows can list the same neighbour twice; keep the sum
    graph.data = np.minimum(graph.data, 1.0)
    return graph


def facility_location(similarity: sparse.csr_matrix, *, n_select: int) -> NDArray[np.int64]:
    """Lazy greedy maximisation of ``F(S) = Σ_i max_{j∈S} sim(i, j)`` on a sparse graph.

    Gains are submodular, so a stale gain is an upper bound: pop the best bound, recompute its
    gain, accept it if it still beats the next bound (ties: lower index first), else push it
    back. Same picks as plain greedy with lowest-index tie-breaking.

    References
    ----------
    Minoux (1978), "Accelerated greedy algorithms for maximizing submodular set functions";
    Mirzasoleiman et al. (2020), "Coresets for data-efficient training" (CRAIG), ICML.
    """
    by_column = similarity.tocsc()  # column j: the rows i that j would serve, and sim(i, j)
    indptr, rows, sims = by_column.indptr, by_column.indices, by_column.data
    covered = np.zeros(similarity.shape[0])

    def gain(j: int) -> float:
        served, value = rows[indptr[j] : indptr[j + 1]], sims[indptr[j] : indptr[j + 1]]
        return float(np.maximum(value - covered[served], 0.0).sum())

    column_sum = np.asarray(by_column.sum(axis=0)).ravel()  # gain of j when nothing is picked
    heap = [(-float(s), j) for j, s in enumerate(column_sum)]
    heapq.heapify(heap)
    order = np.empty(n_select, dtype=np.int64)
    n_picked = 0
    while n_picked < n_select:
        _, j = heapq.heappop(heap)
        entry = (-gain(j), j)
        if heap and entry > heap[0]:
            heapq.heappush(heap, entry)
            continue
        order[n_picked] = j
        n_picked += 1
        served = rows[indptr[j] : indptr[j + 1]]
        covered[served] = np.maximum(covered[served], sims[indptr[j] : indptr[j + 1]])
    return order
