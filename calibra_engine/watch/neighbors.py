"""Fingerprint index of the episodes recorded so far: nearest earlier episode of a new one.

Watch mode scores one episode at a time, so the within-batch duplicate search of the audit
sees nothing to compare with. :class:`FingerprintIndex` keeps the trajectory fingerprints
(:func:`~calibra_engine.metrics.fingerprint.trajectory_fingerprint`) and content hashes of
every episode so far. It builds a ``scipy.spatial.cKDTree`` over their top principal
directions whenever the scorer refreshes its reference, and keeps the episodes added since in
a small tail that is searched exhaustively. A query costs O(log n + tail), never O(n · F).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["FingerprintIndex", "Nearest"]


@dataclass(frozen=True)
class Nearest:
    """The closest earlier episode of a query fingerprint.

    Attributes
    ----------
    distance : float
        RMS fingerprint distance (Euclidean distance / sqrt(n_features)), in dataset
        range-scale units; NaN when there is no earlier finite fingerprint.
    position : int
        Index position (order of :meth:`FingerprintIndex.add`) of that episode; -1 if none.
    """

    distance: float
    position: int


class FingerprintIndex:
    """Fingerprints and content hashes of the episodes so far.

    Parameters
    ----------
    n_components : int, default=8
        Dimensions of the tree's space (k-d trees slow down sharply past ~8).
    n_candidates : int, default=8
        Tree candidates re-ranked by their exact full-space distance.
    near_radius : float
        RMS distance within which the search is exact (a projection never lengthens a
        distance, so a radius query in the reduced space finds every row that can be within
        it): the audit's near-duplicate radius,
        :func:`calibra_engine.audit.duplicates.near_radius`.
    """

    def __init__(self, *, near_radius: float, n_components: int = 8, n_candidates: int = 8) -> None:
        self.n_components = n_components
        self.n_candidates = n_candidates
        self.near_radius = near_radius
        self._rows = np.zeros((0, 0))
        self._tree_rows = 0
        self._tail: list[NDArray[np.float64]] = []
        self._hashes: dict[int, list[int]] = {}
        self._center = np.zeros(0)
        self._directions: NDArray[np.float64] | None = None
        self._tree = None
        self.typical_distance = np.nan

    def __len__(self) -> int:
        return self._tree_rows + len(self._tail)

    def rebuild(self, fingerprints: NDArray[np.float64], hashes: NDArray[np.uint64]) -> None:
        """Replace the contents with ``fingerprints`` (n, F) and their ``hashes`` (n,)."""
        from scipy.spatial import cKDTree

        rows = np.asarray(fingerprints, dtype=np.float64)
        self._rows, self._tree_rows, self._tail = rows, rows.shape[0], []
        self._hashes = {}
        for position, value in enumerate(np.asarray(hashes, dtype=np.uint64).tolist()):
            self._hashes.setdefault(value, []).append(position)
        finite = rows[np.isfinite(rows).all(axis=1)] if rows.size else rows
        if finite.shape[0] == 0:
            self._tree, self.typical_distance = None, np.nan
            return
        self._center = finite.mean(axis=0)
        centred = finite - self._center
        self._directions = None
        if finite.shape[1] > self.n_components:
            sample = centred[:: max(1, finite.shape[0] // 4096)]
            self._directions = _top_directions(sample, self.n_components)
        self._finite_positions = np.flatnonzero(np.isfinite(rows).all(axis=1))
        reduced = self._project(finite)
        self._tree = cKDTree(reduced)
        self.typical_distance = np.nan
        if finite.shape[0] > 1:  # nearest other row in the tree's space: a typical spacing
            distance, _ = self._tree.query(reduced, k=2)
            distance = distance[:, 1][np.isfinite(distance[:, 1])] / np.sqrt(rows.shape[1])
            self.typical_distance = float(np.median(distance)) if distance.size else np.nan

    def _project(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        centred = rows - self._center
        return centred if self._directions is None else centred @ self._directions

    def add(self, fingerprint: NDArray[np.float64], content_hash: int) -> int:
        """Append one episode; returns its index position."""
        position = len(self)
        self._tail.append(np.asarray(fingerprint, dtype=np.float64))
        self._hashes.setdefault(int(content_hash), []).append(position)
        return position

    def same_hash(self, content_hash: int) -> list[int]:
        """Index positions of earlier episodes with this content hash (to verify bit by bit)."""
        return list(self._hashes.get(int(content_hash), ()))

    def _row(self, position: int) -> NDArray[np.float64]:
        if position < self._tree_rows:
            return self._rows[position]
        return self._tail[position - self._tree_rows]

    def nearest(self, fingerprint: NDArray[np.float64]) -> Nearest:
        """Closest earlier episode of ``fingerprint`` (shape (F,)); see :class:`Nearest`."""
        query = np.asarray(fingerprint, dtype=np.float64)
        if not np.isfinite(query).all() or len(self) == 0:
            return Nearest(np.nan, -1)
        candidates = self._tree_candidates(query) + list(
            range(self._tree_rows, self._tree_rows + len(self._tail))
        )
        if not candidates:
            return Nearest(np.nan, -1)
        rows = np.stack([self._row(p) for p in candidates])
        with np.errstate(invalid="ignore"):
            distance = np.sqrt(((rows - query) ** 2).sum(axis=1)) / np.sqrt(query.size)
        distance = np.where(np.isfinite(distance), distance, np.inf)
        best = int(np.argmin(distance))
        if not np.isfinite(distance[best]):
            return Nearest(np.nan, -1)
        return Nearest(float(distance[best]), int(candidates[best]))

    def _tree_candidates(self, query: NDArray[np.float64]) -> list[int]:
        if self._tree is None:
            return []
        reduced = self._project(query[None, :])[0]
        n_query = min(self.n_candidates, self._tree.n)
        _, found = self._tree.query(reduced, k=n_query)
        found = np.atleast_1d(found)
        within = self._tree.query_ball_point(reduced, r=self.near_radius * np.sqrt(query.size))
        rows = np.unique(np.concatenate([found[found < self._tree.n], np.asarray(within, int)]))
        return self._finite_positions[rows.astype(np.int64)].tolist()


def _top_directions(sample: NDArray[np.float64], n_components: int) -> NDArray[np.float64]:
    """Top ``n_components`` principal directions (F, k) of centred rows ``sample`` (n, F).

    With fewer rows than features, the eigenvectors of the n x n Gram matrix give the same
    subspace (``directions = sample.T @ u / sqrt(eigenvalue)``) for O(n² F + n³) instead of
    the O(F³) eigendecomposition of the F x F scatter matrix. Directions of (numerically)
    zero variance are dropped, so fewer than ``n_components`` come back when the rows span
    fewer; every row is then a candidate of :meth:`FingerprintIndex.nearest` anyway
    (``n_candidates`` >= their number).
    """
    n_rows, n_features = sample.shape
    if n_rows >= n_features:
        _, vectors = np.linalg.eigh(sample.T @ sample)  # ascending eigenvalues
        return vectors[:, ::-1][:, :n_components]
    values, vectors = np.linalg.eigh(sample @ sample.T)
    values, vectors = values[::-1][:n_components], vectors[:, ::-1][:, :n_components]
    kept = values > max(values[0], 0.0) * n_features * np.finfo(np.float64).eps
    if not kept.any():  # all rows equal: no direction has variance, any basis will do
        return np.eye(n_features)[:, :n_components]
    return (sample.T @ vectors[:, kept]) / np.sqrt(values[kept])
