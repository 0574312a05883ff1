"""Live mode's dataset so far: the scored episodes, as one batch, one report and one embedding.

The watcher thread calls :meth:`LiveDataset.append` once per scored episode (cheap: the
batch and result are kept in lists); the renderer calls :meth:`LiveDataset.snapshot`,
which concatenates, builds the report and recomputes the PCA embedding once for every
episode that arrived since the last snapshot. Nothing here knows viser or Rerun.

Embedding: the 2-D / 3-D PCA of :func:`calibra_engine.coreset.features.episode_features`
(the features ``calibra inspect`` plots for a finished dataset, without the coreset plan) is
recomputed on the whole dataset so far. Recomputing keeps every point where an offline
``calibra inspect`` of the same episodes would put it; projecting on a frozen basis would
drift as the dataset's scales change. To keep the picture steady, each component's sign is
flipped when that makes it agree with the previous embedding on the episodes both contain
(PCA fixes a component only up to sign). Cost: ~0.06 s for 200 and ~0.6 s for 2,000
episodes of 300 steps (2-core machine), once per render, off the panel's thread.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, concat_batches
from calibra_engine.reports import DiagnosticReport, EpisodeResult

__all__ = ["LiveDataset", "LiveSnapshot", "align_signs"]


@dataclass(frozen=True)
class LiveSnapshot:
    """The dataset so far at one moment.

    Attributes
    ----------
    batch : EpisodeBatch
        Every episode scored so far, in arrival order (episode position = arrival rank).
    report : DiagnosticReport
        Their verdicts and per-episode metric values (``per_episode`` arrays of shape
        (n_episodes,), NaN where an episode has no value for a metric).
    pca_2d, pca_3d : ndarray of shape (n_episodes, 2) and (n_episodes, 3), float64
        The embedding (NaN rows for episodes without finite features).
    new_positions : ndarray of shape (n_new,), int64
        Positions that arrived since the previous snapshot (the newest last).
    lines : tuple of str, length n_episodes
        The watcher's operator line of each episode.
    """

    batch: EpisodeBatch
    report: DiagnosticReport
    pca_2d: NDArray[np.float64]
    pca_3d: NDArray[np.float64]
    new_positions: NDArray[np.int64]
    lines: tuple[str, ...]

    @property
    def n_episodes(self) -> int:
        """Episodes so far."""
        return self.batch.n_episodes


def align_signs(
    scores: NDArray[np.float64], previous: NDArray[np.float64] | None
) -> NDArray[np.float64]:
    """Flip columns of ``scores`` whose sign disagrees with ``previous`` on their common rows.

    Parameters
    ----------
    scores : ndarray of shape (n, k)
        New principal-component scores.
    previous : ndarray of shape (m, k) with m <= n, or None
        Scores of the first ``m`` rows from the last embedding; None returns ``scores``.

    Returns
    -------
    ndarray of shape (n, k)
        ``scores`` with column j negated where ``sum_i scores[i, j] * previous[i, j] < 0``
        (NaN rows ignored).
    """
    if previous is None or previous.shape[0] == 0:
        return scores
    m = previous.shape[0]
    agreement = np.nansum(scores[:m] * previous, axis=0)
    return scores * np.where(agreement < 0, -1.0, 1.0)


def _per_episode(values: list[dict[str, float]]) -> dict[str, NDArray[np.float64]]:
    """Per-episode metric dicts as one (n_episodes,) array per metric (NaN where missing)."""
    names = sorted({name for one in values for name in one})
    return {
        name: np.array([one.get(name, math.nan) for one in values], dtype=np.float64)
        for name in names
    }


class LiveDataset:
    """Scored episodes of a recording session, appended from the watcher thread.

    Parameters
    ----------
    root : str
        The watched directory (recorded in the report's ``dataset`` mapping).
    """

    def __init__(self, root: str) -> None:
        self.root = root
        self._lock = threading.Lock()
        self._batches: list[EpisodeBatch] = []
        self._results: list[EpisodeResult] = []
        self._values: list[dict[str, float]] = []
        self._lines: list[str] = []
        self._batch: EpisodeBatch | None = None
        self._n_batched = 0
        self._n_snapshot = 0
        self._pca_3d: NDArray[np.float64] | None = None

    @property
    def n_episodes(self) -> int:
        """Episodes appended so far."""
        with self._lock:
            return len(self._results)

    @property
    def n_pending(self) -> int:
        """Episodes appended since the last snapshot."""
        with self._lock:
            return len(self._results) - self._n_snapshot

    def append(
        self, batch: EpisodeBatch, result: EpisodeResult, values: dict[str, float], line: str
    ) -> None:
        """Add one scored episode (``batch`` holds exactly that episode)."""
        with self._lock:
            self._batches.append(batch)
            self._results.append(result)
            self._values.append(dict(values))
            self._lines.append(line)

    def snapshot(self) -> LiveSnapshot | None:
        """The dataset so far with a fresh embedding; None when nothing arrived since the last."""
        from calibra_engine.coreset.features import episode_features

        with self._lock:
            n = len(self._results)
            if n == self._n_snapshot:
                return None
            parts = self._batches[self._n_batched : n]
            results, values, lines = self._results[:n], self._values[:n], self._lines[:n]
        head = [] if self._batch is None else [self._batch]
        self._batch = concat_batches(head + parts) if len(head + parts) > 1 else parts[0]
        self._n_batched = n
        report = DiagnosticReport(
            dataset={"format": "live", "path": self.root, "episodes": n},
            metrics={},
            episodes=tuple(results),
            per_episode=_per_episode(values),
        )
        features = episode_features(self._batch, report, pca_components=3)
        pca_3d = align_signs(features.pca_3d, self._pca_3d)
        new_positions = np.arange(self._n_snapshot, n, dtype=np.int64)
        self._pca_3d, self._n_snapshot = pca_3d, n
        return LiveSnapshot(self._batch, report, pca_3d[:, :2], pca_3d, new_positions, tuple(lines))
