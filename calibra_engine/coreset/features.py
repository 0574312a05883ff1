"""Episode features for coreset selection: one standardized row per episode.

Three blocks, computed for all episodes at once from the flat columns and ``offsets``:

* **action statistics** per dimension: mean, standard deviation and histogram entropy
  (bits, on shared bins; :func:`~calibra_engine.metrics.coverage.marginal_histograms`),
  each column z-scored;
* **trajectory fingerprint**: the episode resampled at ``n_points`` positions and
  normalized by the dataset median and range
  (:func:`~calibra_engine.metrics.fingerprint.trajectory_fingerprint`), kept in its
  range units so its shape is not distorted;
* **quality**: the episode's quality score (:func:`~calibra_engine.coreset.quality.quality_scores`),
  z-scored.

Each block is scaled to a fixed share of the total variance (``BLOCK_WEIGHTS``), then the
matrix is optionally reduced to its top principal components. User embeddings
(``--embeddings FILE.npy``) replace the three blocks. Episodes whose features are not
finite get NaN rows and ``valid = False``; they never enter a distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import OptionError
from calibra_engine.metrics.coverage import entropy_bits_from_counts, marginal_histograms
from calibra_engine.metrics.fingerprint import trajectory_fingerprint
from calibra_engine.metrics.scales import dataset_scales
from calibra_engine.reports import DiagnosticReport

__all__ = ["BLOCK_WEIGHTS", "EpisodeFeatures", "episode_features", "load_embeddings"]

# Share of the total feature variance given to each block. Statistics and trajectory shape
# weigh alike; quality gets a quarter so diversity is not spent on spreading over quality
# levels (the quality filter handles quality; this only separates otherwise-equal episodes).
BLOCK_WEIGHTS = {"stats": 1.0, "fingerprint": 1.0, "quality": 0.25}
N_FINGERPRINT_POINTS = 16
N_ENTROPY_BINS = 16


@dataclass(frozen=True)
class EpisodeFeatures:
    """Feature rows of every episode (by episode position).

    Attributes
    ----------
    matrix : ndarray of shape (n_episodes, d), float64
        Standardized features (principal-component scores when PCA was applied); rows of
        invalid episodes are NaN.
    names : tuple of str, length d
        Column names (``pc1``... after PCA).
    valid : ndarray of shape (n_episodes,), bool
        True where every feature of the episode is finite.
    pca_2d, pca_3d : ndarray of shape (n_episodes, 2) and (n_episodes, 3), float64
        Top principal-component scores for plots (zero-padded when d < 3; NaN rows for
        invalid episodes).
    explained_variance : ndarray of shape (k,)
        Fraction of the total variance explained by each kept component (k = d after PCA,
        else the top 3).
    """

    matrix: NDArray[np.float64]
    names: tuple[str, ...]
    valid: NDArray[np.bool_]
    pca_2d: NDArray[np.float64]
    pca_3d: NDArray[np.float64]
    explained_variance: NDArray[np.float64]


def _zscore(block: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Z-score columns over valid rows; constant columns become 0."""
    mean = block[valid].mean(axis=0)
    std = block[valid].std(axis=0)
    safe = np.where(std > 0, std, 1.0)
    return np.where(std > 0, (block - mean) / safe, 0.0)


def _weighted(block: NDArray[np.float64], valid: NDArray[np.bool_], weight: float) -> NDArray:
    """Centre ``block`` and scale it so its total variance over valid rows is ``weight``."""
    centred = block - block[valid].mean(axis=0)
    total = float((centred[valid] ** 2).sum(axis=1).mean())
    return centred * np.sqrt(weight / total) if total > 0 else np.zeros_like(block)


def _action_statistics(batch: EpisodeBatch) -> tuple[NDArray[np.float64], list[str]]:
    """Per-episode mean, std and entropy (bits) of every action dimension, (n, 3·d)."""
    values = batch.action.astype(np.float64)
    lengths = batch.lengths[:, None]
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf propagate: the row is invalid
        mean = np.add.reduceat(values, batch.offsets[:-1], axis=0) / lengths
        centred = values - np.repeat(mean, batch.lengths, axis=0)
        std = np.sqrt(np.add.reduceat(centred * centred, batch.offsets[:-1], axis=0) / lengths)
    counts = marginal_histograms(batch, n_bins=N_ENTROPY_BINS).counts
    entropy = entropy_bits_from_counts(counts)
    entropy[~np.isfinite(mean).all(axis=1)] = np.nan  # histograms skip NaN steps; we do not
    names = [f"{stat}:{name}" for stat in ("mean", "std", "entropy") for name in batch.action_names]
    return np.concatenate([mean, std, entropy], axis=1), names


def _raw_blocks(
    batch: EpisodeBatch, report: DiagnosticReport | None
) -> list[tuple[str, NDArray[np.float64], list[str]]]:
    from calibra_engine.coreset.quality import quality_scores

    stats, stat_names = _action_statistics(batch)
    fingerprint = trajectory_fingerprint(
        batch, n_points=N_FINGERPRINT_POINTS, scales=dataset_scales(batch)
    )
    fingerprint_names = [
        f"fingerprint:{k:02d}:{name}"
        for k in range(N_FINGERPRINT_POINTS)
        for name in batch.action_names
    ]
    blocks = [("stats", stats, stat_names), ("fingerprint", fingerprint, fingerprint_names)]
    if report is not None:
        blocks.append(("quality", quality_scores(report)[:, None], ["quality"]))
    return blocks


def _principal_components(
    matrix: NDArray[np.float64], valid: NDArray[np.bool_], n_components: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Scores on the top ``n_components`` directions and their explained-variance fractions."""
    centred = matrix[valid] - matrix[valid].mean(axis=0)
    if centred.shape[0] < centred.shape[1]:  # few episodes: thin SVD of the (n, d) rows
        singular, directions = np.linalg.svd(centred, full_matrices=False)[1:]
        eigenvalues, directions = singular**2, directions.T
    else:  # d×d covariance, never n×n
        eigenvalues, directions = np.linalg.eigh(centred.T @ centred)
        eigenvalues, directions = eigenvalues[::-1], directions[:, ::-1]
    k = min(n_components, directions.shape[1])  # thin SVD: at most n_valid directions
    total = float(np.clip(eigenvalues, 0.0, None).sum())
    fractions = np.clip(eigenvalues[:k], 0.0, None) / total if total > 0 else np.zeros(k)
    scores = np.full((matrix.shape[0], k), np.nan)
    scores[valid] = centred @ directions[:, :k]
    return scores, fractions


def _padded(scores: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    out = np.zeros((scores.shape[0], width))
    k = min(width, scores.shape[1])
    out[:, :k] = scores[:, :k]
    out[~np.isfinite(scores).all(axis=1)] = np.nan
    return out


def _check_embeddings(embeddings: NDArray, n_episodes: int) -> NDArray[np.float64]:
    array = np.asarray(embeddings)
    if array.ndim != 2 or array.shape[0] != n_episodes or array.shape[1] < 1:
        raise OptionError(
            f"expected embeddings of shape ({n_episodes}, D) (row i = episode position i); "
            f"found shape {array.shape}"
        )
    if not np.issubdtype(array.dtype, np.number) or np.iscomplexobj(array):
        raise OptionError(f"expected real numeric embeddings; found dtype {array.dtype}")
    return array.astype(np.float64)


def episode_features(
    batch: EpisodeBatch,
    report: DiagnosticReport | None = None,
    *,
    pca_components: int | None = 16,
    embeddings: NDArray | None = None,
) -> EpisodeFeatures:
    """Standardized feature row of every episode, for distances between episodes.

    Parameters
    ----------
    batch : EpisodeBatch
    report : DiagnosticReport or None, default=None
        Audit of ``batch``; adds the quality block when given.
    pca_components : int or None, default=16
        Keep this many principal components (fewer when d or the number of valid episodes
        is smaller); None keeps the standardized columns.
    embeddings : ndarray of shape (n_episodes, D) or None, default=None
        User features replacing the computed blocks; z-scored per column.

    Returns
    -------
    EpisodeFeatures

    Raises
    ------
    OptionError
        ``pca_components`` < 1, or embeddings of the wrong shape or dtype.
    """
    if pca_components is not None and pca_components < 1:
        raise OptionError(f"pca_components must be at least 1 or None; found {pca_components}")
    if embeddings is not None:
        user = _check_embeddings(embeddings, batch.n_episodes)
        blocks = [("embedding", user, [f"embedding:{j}" for j in range(user.shape[1])])]
    else:
        blocks = _raw_blocks(batch, report)
    valid = np.ones(batch.n_episodes, dtype=bool)
    for _, block, _ in blocks:
        valid &= np.isfinite(block).all(axis=1)
    parts, names = [], []
    if valid.any():
        for kind, block, block_names in blocks:
            clean = np.where(valid[:, None], block, 0.0)
            if kind in ("stats", "quality", "embedding"):
                clean = _zscore(clean, valid)
            if kind in BLOCK_WEIGHTS:
                clean = _weighted(clean, valid, BLOCK_WEIGHTS[kind])
            parts.append(clean)
            names += block_names
        matrix = np.concatenate(parts, axis=1)
    else:
        matrix = np.zeros((batch.n_episodes, sum(b.shape[1] for _, b, _ in blocks)))
        names = [n for _, _, block_names in blocks for n in block_names]
    matrix[~valid] = np.nan
    return _reduce(matrix, tuple(names), valid, pca_components)


def _reduce(
    matrix: NDArray[np.float64],
    names: tuple[str, ...],
    valid: NDArray[np.bool_],
    pca_components: int | None,
) -> EpisodeFeatures:
    n_valid = int(valid.sum())
    if n_valid == 0:
        empty = np.full((matrix.shape[0], 3), np.nan)
        return EpisodeFeatures(matrix, names, valid, empty[:, :2], empty, np.zeros(0))
    wanted = 3 if pca_components is None else max(3, pca_components)
    scores, fractions = _principal_components(matrix, valid, min(wanted, matrix.shape[1]))
    if pca_components is not None:
        k = min(pca_components, scores.shape[1])
        matrix, fractions = scores[:, :k], fractions[:k]
        names = tuple(f"pc{j + 1}" for j in range(k))
    else:
        fractions = fractions[:3]
    return EpisodeFeatures(
        matrix=matrix,
        names=names,
        valid=valid,
        pca_2d=_padded(scores, 2),
        pca_3d=_padded(scores, 3),
        explained_variance=fractions,
    )


def load_embeddings(path: str | Path, *, n_episodes: int) -> NDArray[np.float64]:
    """Read a user embedding matrix from a ``.npy`` file (never unpickled).

    Parameters
    ----------
    path : path
        ``FILE.npy`` holding a real (n_episodes, D) array; row i is episode position i.
    n_episodes : int
        Episodes in the dataset, checked against the row count.

    Returns
    -------
    ndarray of shape (n_episodes, D), float64

    Raises
    ------
    OptionError
        Not a ``.npy`` file, unreadable, an object (pickled) array, or the wrong shape.
    """
    path = Path(path)
    if path.suffix != ".npy":
        raise OptionError(f"expected embeddings in a .npy file (numpy.save); found '{path.name}'")
    try:
        array = np.load(path, allow_pickle=False)
    except ValueError as err:  # object arrays need pickle: refused
        raise OptionError(
            f"cannot read {path.name}: it holds Python objects (pickle), which calibra never "
            "loads; save a numeric (N, D) array"
        ) from err
    except OSError as err:
        raise OptionError(f"cannot read embeddings {path}: {err}") from err
    if not isinstance(array, np.ndarray):
        raise OptionError(f"expected one array in {path.name} (.npy); found an archive")
    try:
        return _check_embeddings(array, n_episodes)
    except OptionError as err:
        raise OptionError(f"{err} in {path.name}") from err
