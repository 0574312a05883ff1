"""Coreset selection orders on episode feature matrices (validation and public entry points).

Every function takes plain ``(n, d)`` float features (already standardised, no dataset I/O),
validates them once and calls a kernel in :mod:`~calibra_engine.coreset.farthest_point` or
:mod:`~calibra_engine.coreset.baselines`. An order is an int64 array of distinct row indices;
its first K entries are the coreset of size K.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from calibra_engine.coreset.baselines import facility_location, herding, knn_similarity
from calibra_engine.coreset.farthest_point import (
    GreedyPermutation,
    approximate_greedy,
    exact_greedy,
)
from calibra_engine.errors import OptionError

__all__ = [
    "EXACT_MAX_N",
    "GreedyPermutation",
    "approximate_greedy_permutation",
    "coverage_mean_distance",
    "facility_location_order",
    "greedy_permutation",
    "herding_order",
    "kcenter_radius",
    "quality_order",
    "random_order",
    "select_order",
]

# Above this many rows, method="auto" uses the approximate order. Measured with
# benchmarks/bench_coreset.py on 2 shared cores (16-D, 20 clusters, 30 % kept, load ~4): exact
# 50k 6.1 s and 100k 20.6 s against approximate 0.5 s and 1.3 s (500k: 9.5 s), approximate
# radius ≤ 1.017× exact at 10 % and 30 % kept.
EXACT_MAX_N = 50_000


def _as_features(features: ArrayLike) -> NDArray[np.float64]:
    """Return features as a C-contiguous float64 (n, d) array; reject NaN/inf rows."""
    array = np.ascontiguousarray(features, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0:
        raise OptionError(
            f"expected features of shape (n, d) with n ≥ 1; found shape {array.shape}"
        )
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise OptionError(
            f"expected finite features; found NaN or inf in {rows.size} row(s), first in row "
            f"{rows[0]} (drop or impute those episodes before selection)"
        )
    return array


def _check_n_select(n_select: int, n: int) -> int:
    if not 1 <= n_select <= n:
        raise OptionError(f"expected 1 ≤ n_select ≤ {n} (the number of rows); found {n_select}")
    return int(n_select)


def _default_start(features: NDArray[np.float64], start: int | None) -> int:
    """``start`` if given (checked), else the row nearest the feature mean (medoid-like)."""
    n = features.shape[0]
    if start is None:
        return int((((features - features.mean(axis=0)) ** 2).sum(axis=1)).argmin())
    if not 0 <= start < n:
        raise OptionError(f"expected 0 ≤ start < {n}; found start={start}")
    return int(start)


def greedy_permutation(
    features: ArrayLike,
    *,
    start: int | None = None,
    rng: np.random.Generator | int = 0,
    n_select: int | None = None,
) -> GreedyPermutation:
    """Exact greedy farthest-point (k-center) permutation of the rows.

    ``order[0]`` is ``start``; each next entry is the row farthest (Euclidean) from the rows
    already picked, so ``order[:K]`` is Gonzalez's greedy k-center coreset for every K (a
    2-approximation of the optimal covering radius).

    Parameters
    ----------
    features : array_like of shape (n, d)
        Standardised episode features; finite.
    start : int or None, default=None
        First row; None picks the row nearest the feature mean.
    rng : numpy.random.Generator or int, default=0
        Accepted for a uniform signature; the exact order is deterministic and ignores it.
    n_select : int or None, default=None
        Length k of the order; None means n.

    Returns
    -------
    GreedyPermutation
        ``order`` (k,) int64 and exact ``radius`` (k,) float64 in feature units.

    Raises
    ------
    OptionError
        Non-finite features (names the first bad row), ``n_select`` outside [1, n], or
        ``start`` outside [0, n).

    Notes
    -----
    Picks equal the plain loop ``d = ((X - X[j])**2).sum(1); np.minimum(m, d, out=m);
    j = m.argmax()`` (up to exact distance ties); block pruning with the triangle inequality
    skips most distance updates. O(n·k·d) worst case, O(n·d) memory.

    References
    ----------
    Gonzalez (1985), "Clustering to minimize the maximum intercluster distance",
    Theor. Comput. Sci. 38:293-306.
    """
    del rng  # deterministic
    array = _as_features(features)
    n = array.shape[0]
    k = _check_n_select(n if n_select is None else n_select, n)
    return exact_greedy(array, start=_default_start(array, start), n_select=k)


def approximate_greedy_permutation(
    features: ArrayLike,
    *,
    n_select: int,
    rng: np.random.Generator | int = 0,
    start: int | None = None,
    eps: float = 0.05,
    group_size: int = 8192,
) -> GreedyPermutation:
    """Approximate greedy farthest-point permutation for large n.

    Picks in rounds with one global threshold: with R the largest min-distance bound, every
    row whose min-distance to the picks is at least ``R / (1 + eps)`` is a candidate, and a
    maximal subset of candidates that are ``R / (1 + eps)`` apart is accepted at once, in
    order of decreasing min-distance. Each pick is therefore within a factor (1 + eps) of the
    exact greedy choice at its step, so every prefix ``order[:K]`` is a good k-center set.

    Parameters
    ----------
    features : array_like of shape (n, d)
        Standardised episode features; finite.
    n_select : int
        Length k of the order, 1 ≤ k ≤ n.
    rng : numpy.random.Generator or int, default=0
        Accepted for a uniform signature; the order is deterministic and ignores it.
    start : int or None, default=None
        First row; None picks the row nearest the feature mean.
    eps : float, default=0.05
        Round threshold (distance ratio). 0.05 keeps the radius within 1.01× exact on
        clustered 16-D data (benchmarks/bench_coreset.py); 0.025 doubles the rounds and
        0.1 quadruples the candidate pairs, both slower.
    group_size : int, default=8192
        Most candidates examined together in one round (the rest wait for the next round),
        so the pairwise separation search holds at most ``group_size**2 / 2`` pairs however
        dense the data. Clustered 16-D data at 500k rows has rounds of up to ~28k candidates.

    Returns
    -------
    GreedyPermutation
        ``order`` (k,) distinct int64; ``radius`` (k,) an upper bound on the covering radius
        of each prefix, non-increasing.

    Raises
    ------
    OptionError
        Non-finite features, ``n_select`` outside [1, n], ``start`` outside [0, n), ``eps``
        not positive or ``group_size`` < 2.

    Notes
    -----
    Why this method (issue #3, 500k rows, 30 % kept, 2 cores): the former per-group quotas
    reran exhausted KD groups from scratch (28-78 s). A shared threshold needs no quota: a
    round's picks always extend the previous prefix. Min-distances are upper bounds (real
    distances to a pick), refreshed with a cKDTree query only for rows entering a round's
    band, cut off at the band floor. Shuffled batches with a tournament merge cover each row
    only by picks of its own 1,000-row batch, which in 16-D inflates the radius by about
    (n / 1000)^(1/16) (~1.5× at 500k), over the 1.10 budget; PCA-8 bucket FPS
    (``fpsample``) neither honours ``start`` nor measures radius in the original space.
    Memory: features plus one reordered copy, O(n·d); no n×k matrix.

    References
    ----------
    Har-Peled & Mendel (2006), "Fast construction of nets in low-dimensional metrics and
    their applications", SIAM J. Comput. 35(5) (approximate greedy permutations).
    """
    del rng  # deterministic
    array = _as_features(features)
    k = _check_n_select(n_select, array.shape[0])
    if not eps > 0.0:
        raise OptionError(f"expected eps > 0; found eps={eps}")
    if group_size < 2:
        raise OptionError(f"expected group_size ≥ 2; found group_size={group_size}")
    first = _default_start(array, start)
    return approximate_greedy(array, start=first, n_select=k, eps=eps, band_cap=group_size)


def select_order(
    features: ArrayLike,
    *,
    n_select: int,
    method: str = "auto",
    exact_max_n: int = EXACT_MAX_N,
    rng: np.random.Generator | int = 0,
    start: int | None = None,
) -> GreedyPermutation:
    """Greedy farthest-point permutation, exact up to ``exact_max_n`` rows, else approximate.

    Parameters
    ----------
    features : array_like of shape (n, d)
        Standardised episode features; finite.
    n_select : int
        Length k of the order, 1 ≤ k ≤ n.
    method : {"auto", "exact", "approx"}, default="auto"
        "auto" is "exact" when n ≤ ``exact_max_n``.
    exact_max_n : int, default=EXACT_MAX_N (50,000)
        Threshold for "auto", chosen from benchmarks/bench_coreset.py timings.
    rng : numpy.random.Generator or int, default=0
        Passed on (both orders are deterministic).
    start : int or None, default=None
        First row; None picks the row nearest the feature mean.

    Returns
    -------
    GreedyPermutation

    Raises
    ------
    OptionError
        Unknown ``method``, and everything the chosen function raises.
    """
    if method not in ("auto", "exact", "approx"):
        raise OptionError(f"expected method 'auto', 'exact' or 'approx'; found {method!r}")
    n = np.shape(features)[0]
    if method == "exact" or (method == "auto" and n <= exact_max_n):
        return greedy_permutation(features, start=start, rng=rng, n_select=n_select)
    return approximate_greedy_permutation(features, n_select=n_select, rng=rng, start=start)


def _nearest_selected_distance(features: ArrayLike, selected: ArrayLike) -> NDArray[np.float64]:
    array = _as_features(features)
    rows = np.asarray(selected, dtype=np.int64)
    if rows.ndim != 1 or rows.size == 0 or rows.min() < 0 or rows.max() >= array.shape[0]:
        raise OptionError(
            f"expected a non-empty 1-D array of row indices in [0, {array.shape[0]}); "
            f"found shape {rows.shape}"
            + (f", range [{rows.min()}, {rows.max()}]" if rows.size else "")
        )
    dist, _ = cKDTree(array[rows]).query(array, k=1, workers=-1)
    return np.asarray(dist, dtype=np.float64)


def kcenter_radius(features: ArrayLike, selected: ArrayLike) -> float:
    """Covering radius: max over rows of the Euclidean distance to the nearest selected row.

    Parameters
    ----------
    features : array_like of shape (n, d)
    selected : array_like of int, shape (k,)

    Returns
    -------
    float
        In feature units; KD-tree on the selected rows (never an n×k matrix).
    """
    return float(_nearest_selected_distance(features, selected).max())


def coverage_mean_distance(features: ArrayLike, selected: ArrayLike) -> float:
    """Mean over rows of the Euclidean distance to the nearest selected row (feature units)."""
    return float(_nearest_selected_distance(features, selected).mean())


def random_order(n: int, *, n_select: int, rng: np.random.Generator | int = 0) -> NDArray[np.int64]:
    """Uniformly random order of ``n_select`` distinct rows out of ``n`` (seeded)."""
    k = _check_n_select(n_select, n)
    return np.random.default_rng(rng).permutation(n)[:k].astype(np.int64)


def herding_order(features: ArrayLike, *, n_select: int) -> NDArray[np.int64]:
    """Kernel herding with a linear kernel: greedy matching of the feature mean.

    Each pick minimises the distance between the running selection mean and the mean of all
    rows; the first pick is the row nearest the mean. O(n·d) per pick.

    References
    ----------
    Welling (2009), "Herding dynamical weights to learn", ICML; Chen, Welling & Smola (2010),
    "Super-samples from kernel herding", UAI.
    """
    array = _as_features(features)
    return herding(array, n_select=_check_n_select(n_select, array.shape[0]))


def facility_location_order(
    features: ArrayLike, *, n_select: int, n_neighbors: int = 15
) -> NDArray[np.int64]:
    """Lazy-greedy facility location on a sparse kNN similarity graph.

    Maximises ``Σ_i max_{j∈S} sim(i, j)`` with ``sim = exp(-d²/σ²)`` on each row's
    ``n_neighbors`` nearest rows (σ: median distance to the last neighbour), never dense.

    Parameters
    ----------
    features : array_like of shape (n, d)
    n_select : int
        1 ≤ n_select ≤ n.
    n_neighbors : int, default=15
        Graph degree (CRAIG-style sparse facility location uses 10-20).

    Returns
    -------
    ndarray of int64, shape (n_select,)

    Raises
    ------
    OptionError
        Non-finite features, ``n_select`` outside [1, n], or ``n_neighbors`` < 1.
    """
    array = _as_features(features)
    k = _check_n_select(n_select, array.shape[0])
    if n_neighbors < 1:
        raise OptionError(f"expected n_neighbors ≥ 1; found {n_neighbors}")
    return facility_location(knn_similarity(array, n_neighbors=n_neighbors), n_select=k)


def quality_order(scores: ArrayLike, *, n_select: int) -> NDArray[np.int64]:
    """Rows by descending quality score; equal scores keep row order (stable).

    Raises
    ------
    OptionError
        ``scores`` not 1-D, containing NaN (names the first row), or bad ``n_select``.
    """
    values = np.asarray(scores, dtype=np.float64)
    if values.ndim != 1:
        raise OptionError(f"expected 1-D scores; found shape {values.shape}")
    if np.isnan(values).any():
        raise OptionError(
            f"expected scores without NaN; found NaN in row {np.isnan(values).argmax()}"
        )
    k = _check_n_select(n_select, values.size)
    return np.argsort(-values, kind="stable")[:k].astype(np.int64)
