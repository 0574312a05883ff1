"""Top principal variances and directions of n×D step data at cost linear in D.

A d×d covariance is exact and cheap while ``d`` is small, but at d = 10,000 it takes 800 MB
and its decomposition O(d³). Here the covariance is formed only up to
:data:`MAX_COVARIANCE_DIMS` dimensions; past that the n×n Gram matrix of the (few) rows is
decomposed instead, and when both n and d are large a randomized range finder with power
iterations (Halko, Martinsson & Tropp 2011) extracts the top components from O((n + d) k)
memory. Rows are read in chunks, so no float64 copy of the whole data is made.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.blas_threads import one_blas_thread

__all__ = ["MAX_COVARIANCE_DIMS", "PrincipalComponents", "top_components"]

MAX_COVARIANCE_DIMS = (
    512  # d×d float64 covariance ≤ 2 MB, O(d³) ≤ 0.1 s; past it, Gram or randomized
)
_CHUNK_ENTRIES = 1 << 22  # rows per chunk × d ≤ 4M float64 (32 MB) of temporaries
_OVERSAMPLING = 10  # extra random directions of the range finder (Halko et al. §4.2)
_POWER_ITERATIONS = 4  # enough for a gap between the top variances and the rest (§4.5)


@dataclass(frozen=True)
class PrincipalComponents:
    """Top components of the sample covariance of finite, scaled rows.

    Attributes
    ----------
    variances : ndarray of shape (k,)
        Largest covariance eigenvalues, descending (divisor n - 1), in squared scaled units.
    directions : ndarray of shape (d, k)
        Their orthonormal eigenvectors as columns.
    total_variance : float
        Trace of the covariance (sum of all d eigenvalues).
    mean : ndarray of shape (d,)
        Mean of the finite scaled rows.
    n_rows : int
        Finite rows used.
    """

    variances: NDArray[np.float64]
    directions: NDArray[np.float64]
    total_variance: float
    mean: NDArray[np.float64]
    n_rows: int


def _chunks(values: NDArray, scale: NDArray[np.float64]):
    """Yield finite rows of ``values / scale`` in float64 chunks of at most ~32 MB."""
    step = max(1, _CHUNK_ENTRIES // max(values.shape[1], 1))
    for start in range(0, values.shape[0], step):
        chunk = values[start : start + step].astype(np.float64)
        finite = np.isfinite(chunk @ np.ones(chunk.shape[1]))  # a row sum: NaN/inf propagate
        chunk = chunk if finite.all() else chunk[finite]
        chunk /= scale
        yield chunk


def _mean(values: NDArray, scale: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    total, n_rows = np.zeros(values.shape[1]), 0
    for chunk in _chunks(values, scale):
        total += chunk.sum(axis=0)
        n_rows += chunk.shape[0]
    return total / max(n_rows, 1), n_rows


def _one_pass_moments(values, scale):
    """Mean, scatter matrix Σ(x - mean)(x - mean)ᵀ and count of the finite scaled rows.

    One pass: sums about a shift (the first chunk's mean, close to the mean, so the
    correction n·δδᵀ loses no precision), instead of a pass for the mean and one for the
    scatter; (0, 0, 0) for no finite row.
    """
    n_dims = values.shape[1]
    shift, total, scatter, n_rows = None, np.zeros(n_dims), np.zeros((n_dims, n_dims)), 0
    for chunk in _chunks(values, scale):
        if not chunk.shape[0]:
            continue
        shift = chunk.mean(axis=0) if shift is None else shift
        chunk -= shift
        total += chunk.sum(axis=0)
        scatter += chunk.T @ chunk
        n_rows += chunk.shape[0]
    if not n_rows:
        return np.zeros(n_dims), scatter, 0
    offset = total / n_rows
    scatter -= n_rows * np.outer(offset, offset)
    return shift + offset, scatter, n_rows


def _covariance_components(scatter, n_rows, n_keep):
    covariance = scatter / (n_rows - 1)
    vectors, variances, _ = np.linalg.svd(covariance)  # PSD: singular = eigen, descending
    return variances[:n_keep], vectors[:, :n_keep], float(variances.sum())


def _gram_components(values, scale, mean, n_rows, n_keep):
    rows = np.concatenate(list(_chunks(values, scale))) - mean  # n < d: (n, d) is small
    gram = rows @ rows.T / (n_rows - 1)
    eigen, vectors = np.linalg.eigh(gram)
    eigen, vectors = np.maximum(eigen[::-1][:n_keep], 0.0), vectors[:, ::-1][:, :n_keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = np.where(eigen > 1e-12 * max(eigen[0], 1e-300), 1 / np.sqrt(eigen), 0.0)
    directions = rows.T @ vectors * inverse / np.sqrt(n_rows - 1)
    return eigen, directions, float(np.trace(gram))


def _times(values, scale, mean, right: NDArray[np.float64]) -> NDArray[np.float64]:
    """(X - mean) @ right over finite rows, chunk by chunk; shape (n_rows, k)."""
    return np.concatenate([(c - mean) @ right for c in _chunks(values, scale)])


def _transpose_times(values, scale, mean, left: NDArray[np.float64]) -> NDArray[np.float64]:
    """(X - mean).T @ left over finite rows, chunk by chunk; shape (d, k)."""
    out, start = np.zeros((values.shape[1], left.shape[1])), 0
    for chunk in _chunks(values, scale):
        out += (chunk - mean).T @ left[start : start + chunk.shape[0]]
        start += chunk.shape[0]
    return out


def _randomized_components(values, scale, mean, n_rows, n_keep, rng):
    n_probe = min(n_keep + _OVERSAMPLING, values.shape[1], n_rows)
    basis, _ = np.linalg.qr(
        _times(values, scale, mean, rng.normal(size=(values.shape[1], n_probe)))
    )
    for _ in range(_POWER_ITERATIONS):  # re-orthonormalize each half step (Halko Alg. 4.4)
        back, _ = np.linalg.qr(_transpose_times(values, scale, mean, basis))
        basis, _ = np.linalg.qr(_times(values, scale, mean, back))
    small = _transpose_times(values, scale, mean, basis).T  # (k, d) = Qᵀ (X - mean)
    _, singular, right = np.linalg.svd(small, full_matrices=False)
    total = sum(float(np.square(c - mean).sum()) for c in _chunks(values, scale))
    variances = singular[:n_keep] ** 2 / (n_rows - 1)
    return variances, right[:n_keep].T, total / (n_rows - 1)


def top_components(
    values: NDArray,
    scale: NDArray[np.float64],
    *,
    n_components: int,
    rng: int = 0,
) -> PrincipalComponents | None:
    """Top ``n_components`` principal components of the finite rows of ``values / scale``.

    Exact (covariance eigenvalues) when d ≤ :data:`MAX_COVARIANCE_DIMS` or the finite rows
    are that few (Gram matrix); otherwise randomized, with a seeded Gaussian test matrix.
    Memory: O(n·k + d·k) beyond a d×d or n×n matrix of at most 2 MB, plus one row chunk.

    Parameters
    ----------
    values : ndarray of shape (n_rows, d)
        Steps, any float dtype; rows holding NaN or inf are skipped.
    scale : ndarray of shape (d,)
        Per-dimension divisor (e.g. the dataset range scale).
    n_components : int
        Components kept (at most d and the number of finite rows).
    rng : int, default=0
        Seed of the randomized path.

    Returns
    -------
    PrincipalComponents or None
        None with fewer than two finite rows.

    References
    ----------
    Halko, Martinsson & Tropp (2011), "Finding structure with randomness", SIAM Review 53(2).
    """
    with one_blas_thread():
        return _top_components(np.asarray(values), np.asarray(scale, np.float64), n_components, rng)


def _top_components(values, scale, n_components, rng) -> PrincipalComponents | None:
    n_dims = values.shape[1]
    if n_dims <= MAX_COVARIANCE_DIMS and n_dims <= values.shape[0]:
        mean, scatter, n_rows = _one_pass_moments(values, scale)
        if n_rows < 2:
            return None
        n_keep = min(n_components, n_dims, n_rows)
        if n_dims <= n_rows:
            variances, directions, total = _covariance_components(scatter, n_rows, n_keep)
            return PrincipalComponents(variances, directions, total, mean, n_rows)
    mean, n_rows = _mean(values, scale)
    if n_rows < 2:
        return None
    n_keep = min(n_components, n_dims, n_rows)
    if n_rows <= MAX_COVARIANCE_DIMS:
        found = _gram_components(values, scale, mean, n_rows, n_keep)
    else:
        found = _randomized_components(
            values, scale, mean, n_rows, n_keep, np.random.default_rng(rng)
        )
    variances, directions, total = found
    return PrincipalComponents(variances, directions, total, mean, n_rows)
