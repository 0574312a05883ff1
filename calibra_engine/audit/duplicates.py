"""Exact and near duplicates as groups, and novelty: the one implementation of every driver.

The in-memory audit, the streamed / Ray audit and ``calibra watch`` link episodes the same
way: two episodes are *linked* when they are bit-identical (an exact twin) or when the RMS
distance of their trajectory fingerprints
(:func:`~calibra_engine.metrics.fingerprint.trajectory_fingerprint`, dataset range-scale
units) is below the near-duplicate claim's threshold (:func:`near_radius`, one number for
every driver). The connected components of the links are the duplicate groups; each keeps
its best member (:func:`group_duplicates`) and the others are flagged with ``duplicate_of``
pointing at it. Only how exact twins are confirmed differs between drivers: element by
element in memory, by a 64-bit content hash and the length across chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.background import SideBySide
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet
from calibra_engine.metrics.fingerprint import (
    FingerprintNeighbors,
    fingerprint_neighbors,
    trajectory_fingerprint,
)
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.metrics.twins import exact_twins, hash_twins
from calibra_engine.reports.report import DuplicateGroup

__all__ = [
    "EXACT_METRIC",
    "NEAR_METRIC",
    "N_FINGERPRINT_POINTS",
    "DuplicateAssignment",
    "DuplicateLinks",
    "batch_links",
    "connected_labels",
    "duplicate_links",
    "group_duplicates",
    "hash_twins",
    "near_radius",
    "neighbor_search",
    "novelty",
]

NEAR_METRIC = "near_duplicate_distance"
EXACT_METRIC = "is_exact_duplicate"
N_FINGERPRINT_POINTS = 32  # fingerprint samples per episode, in every driver


def near_radius(claims: ClaimSet) -> float:
    """RMS fingerprint distance below which two episodes are near copies.

    It is the near-duplicate claim's threshold, so the search radius can neither cap nor
    exceed what the claim asserts; 0 (exact copies only) when that claim is retired.
    """
    claim = claims.for_metric(NEAR_METRIC)
    return 0.0 if claim is None else float(claim.threshold)


@dataclass(frozen=True)
class DuplicateLinks:
    """Which episodes copy which (before grouping), positions in one episode order.

    Attributes
    ----------
    pairs : ndarray of shape (n_links, 2), int64
        Linked positions, lower position first.
    distance : ndarray of shape (n_links,)
        RMS fingerprint distance of each link (0 for a bit-identical pair).
    exact_root : ndarray of shape (n_episodes,), int64
        Earliest bit-identical episode (the episode itself when it has none).
    nearest_distance : ndarray of shape (n_episodes,)
        RMS fingerprint distance to the nearest other episode; NaN when there is none.
    """

    pairs: NDArray[np.int64]
    distance: NDArray[np.float64]
    exact_root: NDArray[np.int64]
    nearest_distance: NDArray[np.float64]


def duplicate_links(
    exact_twin: NDArray[np.int64],
    fingerprints: NDArray[np.floating],
    *,
    radius: float,
    n_features: int | None = None,
    neighbors: FingerprintNeighbors | None = None,
) -> DuplicateLinks:
    """Links between every pair of exact twins or fingerprints closer than ``radius``.

    Parameters
    ----------
    exact_twin : ndarray of shape (n_episodes,), int64
        Earliest bit-identical episode, or -1.
    fingerprints : ndarray of shape (n_episodes, k)
        One origin for all rows; possibly PCA-reduced (distances of the projection).
    radius : float
        RMS distance below which two episodes are linked (:func:`near_radius`).
    n_features : int or None, default=None
        Width of the full fingerprint (distances are divided by its square root); ``k``
        when None.
    neighbors : FingerprintNeighbors or None, default=None
        :func:`neighbor_search` of these arguments when the caller ran it already.

    Returns
    -------
    DuplicateLinks
    """
    n_episodes = exact_twin.size
    scale = _rms_scale(fingerprints, n_features)
    if neighbors is None:
        neighbors = neighbor_search(fingerprints, radius=radius, n_features=n_features)
    within = neighbors.within_position
    distance = neighbors.within_distance / scale
    near = (within >= 0) & (distance < radius)
    rows = np.broadcast_to(np.arange(n_episodes)[:, None], within.shape)[near]
    exact = np.flatnonzero(exact_twin >= 0)
    first = np.concatenate([rows, exact_twin[exact]])
    second = np.concatenate([within[near], exact])
    pairs = np.stack([np.minimum(first, second), np.maximum(first, second)], axis=1)
    return DuplicateLinks(
        pairs=pairs.astype(np.int64).reshape(-1, 2),
        distance=np.concatenate([distance[near], np.zeros(exact.size)]),
        exact_root=np.where(exact_twin >= 0, exact_twin, np.arange(n_episodes)).astype(np.int64),
        nearest_distance=neighbors.nearest_distance / scale,
    )


def _rms_scale(fingerprints: NDArray[np.floating], n_features: int | None) -> float:
    return float(np.sqrt(n_features or fingerprints.shape[1]))


def neighbor_search(
    fingerprints: NDArray[np.floating], *, radius: float, n_features: int | None = None
) -> FingerprintNeighbors:
    """The nearest-row and radius search :func:`duplicate_links` runs (raw distances)."""
    scale = _rms_scale(fingerprints, n_features)
    return fingerprint_neighbors(fingerprints, radius=radius * scale)


def batch_links(batch: EpisodeBatch, scales: DatasetScales, claims: ClaimSet) -> DuplicateLinks:
    """:func:`duplicate_links` of a batch in memory (exact twins confirmed bit by bit).

    The bit-identical check and the neighbour search read only the fingerprints (and the
    batch): they run side by side.
    """
    fingerprints = trajectory_fingerprint(batch, n_points=N_FINGERPRINT_POINTS, scales=scales)
    radius = near_radius(claims)
    with SideBySide() as side:
        twins = side.start(exact_twins, batch, fingerprints=fingerprints)
        neighbors = neighbor_search(fingerprints, radius=radius)
    return duplicate_links(twins.result(), fingerprints, radius=radius, neighbors=neighbors)


def novelty(nearest_distance: NDArray[np.float64], typical: float | None = None) -> NDArray:
    """Nearest-episode distance over the typical one (the median of finite distances).

    ``typical`` is given by watch, whose episodes see only earlier ones; a typical
    distance of 0 or none counts as 1.
    """
    if typical is None:
        finite = nearest_distance[np.isfinite(nearest_distance)]
        typical = float(np.median(finite)) if finite.size else 1.0
    typical = typical if np.isfinite(typical) and typical > 0 else 1.0
    return nearest_distance / typical


@dataclass(frozen=True)
class DuplicateAssignment:
    """Which scored episodes are duplicates of which kept member.

    Attributes
    ----------
    kept_index : ndarray of shape (n_episodes,), int64
        Episode index of the kept member for a duplicate, -1 for every other episode.
    is_exact : ndarray of shape (n_episodes,), bool
        The duplicate is bit-identical to its kept member.
    link_distance : ndarray of shape (n_episodes,)
        RMS distance of the duplicate's closest link in its group (inf for non-duplicates).
    groups : tuple of DuplicateGroup
    """

    kept_index: NDArray[np.int64]
    is_exact: NDArray[np.bool_]
    link_distance: NDArray[np.float64]
    groups: tuple[DuplicateGroup, ...] = ()


def group_duplicates(
    links: DuplicateLinks, badness: NDArray[np.int64], episode_index: NDArray[np.int64]
) -> DuplicateAssignment:
    """Connected components of ``links``, each keeping its least bad member.

    Parameters
    ----------
    links : DuplicateLinks
    badness : ndarray of shape (n_episodes,), int64
        Quality rank from the episode's other flags (lower is better); ties go to the lower
        position.
    episode_index : ndarray of shape (n_episodes,), int64

    Returns
    -------
    DuplicateAssignment
    """
    n_episodes = badness.size
    a, b = links.pairs[:, 0], links.pairs[:, 1]
    label = connected_labels(n_episodes, a, b)
    positions = np.arange(n_episodes)
    order = np.lexsort((positions, badness, label))
    is_first = np.ones(n_episodes, bool)
    is_first[1:] = label[order][1:] != label[order][:-1]
    kept_of_label = np.full(label.max() + 1 if n_episodes else 0, -1, np.int64)
    kept_of_label[label[order][is_first]] = order[is_first]
    kept = kept_of_label[label]
    link_distance = np.full(n_episodes, np.inf)
    np.minimum.at(link_distance, a, links.distance)
    np.minimum.at(link_distance, b, links.distance)
    duplicate = np.isfinite(link_distance) & (kept != positions)
    group_distance = np.zeros(kept_of_label.size)
    np.maximum.at(group_distance, label[a], links.distance)
    return DuplicateAssignment(
        kept_index=np.where(duplicate, episode_index[kept], -1).astype(np.int64),
        is_exact=duplicate & (links.exact_root == links.exact_root[kept]),
        link_distance=np.where(duplicate, link_distance, np.inf),
        groups=_groups(
            label, np.isfinite(link_distance), kept_of_label, group_distance, episode_index
        ),
    )


def connected_labels(
    n_nodes: int, first: NDArray[np.int64], second: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Component label of every node of an undirected graph given by its edges.

    Min-label propagation along the edges with pointer jumping (O(log n) rounds in
    practice; each round is vectorized over all edges), in numpy alone: no scipy.sparse
    import (~0.15 s) for what is usually a few hundred links.

    Parameters
    ----------
    n_nodes : int
    first, second : ndarray of shape (n_edges,), int64
        Edge end points in ``[0, n_nodes)``.

    Returns
    -------
    ndarray of shape (n_nodes,), int64
        One member's position per component (the same for all its members).
    """
    label = np.arange(n_nodes, dtype=np.int64)
    while first.size:  # rounds of propagation, not nodes
        lowest = np.minimum(label[first], label[second])
        joined = label.copy()
        np.minimum.at(joined, first, lowest)
        np.minimum.at(joined, second, lowest)
        jumped = joined[joined]
        while not np.array_equal(jumped, joined):  # pointer jumping to each root
            joined, jumped = jumped, jumped[jumped]
        if np.array_equal(joined, label):
            break
        label = joined
    return label


def _groups(
    label: NDArray[np.int64],
    in_group: NDArray[np.bool_],
    kept_of_label: NDArray[np.int64],
    group_distance: NDArray[np.float64],
    episode_index: NDArray[np.int64],
) -> tuple[DuplicateGroup, ...]:
    """One DuplicateGroup per linked component, in the order of their first member."""
    members = np.flatnonzero(in_group)  # ascending positions
    members = members[np.argsort(label[members], kind="stable")]
    starts = np.flatnonzero(np.r_[True, np.diff(label[members]) != 0]) if members.size else []
    parts = np.split(members, starts[1:]) if members.size else []
    parts.sort(key=lambda part: int(part[0]))
    return tuple(
        DuplicateGroup(
            kept=int(episode_index[kept_of_label[label[part[0]]]]),
            members=tuple(episode_index[part].tolist()),
            distance=float(group_distance[label[part[0]]]),
        )
        for part in parts
    )
