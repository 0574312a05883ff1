"""Bootstrap intervals of statistics of pooled per-episode sums (ratios, entropies, moments).

A statistic of sums (histogram counts, numerator/denominator pairs, moments) is evaluated
on each resample's pooled rows, ``resample_counts @ per_episode_rows``; above 2,000
episodes the rows are first summed into random blocks (:func:`block_sums`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.blas_threads import one_blas_thread
from calibra_engine.errors import OptionError
from calibra_engine.stats.intervals import (
    BootstrapCI,
    _check,
    _generator,
    _result,
    resample_counts,
)

__all__ = [
    "MAX_BOOTSTRAP_UNITS",
    "BootstrapBlocks",
    "block_sums",
    "bootstrap_blocks",
    "bootstrap_statistic_ci",
]

_FEW_ROWS = 12  # up to this many rows, distinct resamples are found and evaluated once
_POOLED_BYTES = 16 * 2**20  # pooled rows handed to the statistic per call (temporaries ~5x)

MAX_BOOTSTRAP_UNITS = 2000
_CHUNK_VALUES = 1 << 17  # gathered values per chunk of block sums (cache-sized)


def block_sums(
    table: NDArray, *, rng: np.random.Generator, max_blocks: int = MAX_BOOTSTRAP_UNITS
) -> NDArray:
    """Sum the rows of ``table`` into at most ``max_blocks`` random, equal-sized blocks.

    For a statistic of pooled per-episode sums (a mean, a ratio, histogram counts,
    moments), resampling iid random blocks of b episodes has the same variance as
    resampling the episodes themselves (block sums are iid with b times the episode
    variance, and there are n / b of them), so the bootstrap interval is unchanged in
    expectation while each resample costs O(max_blocks) instead of O(n_episodes).
    Tables with at most ``max_blocks`` rows are returned as they are.

    Parameters
    ----------
    table : ndarray of shape (n_episodes, m)
        Additive per-episode quantities.
    rng : numpy.random.Generator
    max_blocks : int, default=2000

    Returns
    -------
    ndarray of shape (min(n_episodes, max_blocks), m)
    """
    n_rows = table.shape[0]
    if n_rows <= max_blocks:
        return table
    order, bounds = _block_draw(n_rows, rng, max_blocks)
    per_block = (n_rows // max_blocks + 1) * max(table.shape[1], 1)
    step = max(1, _CHUNK_VALUES // per_block)
    parts = []
    for first in range(0, max_blocks, step):  # chunks of blocks: no (n, m) gathered copy
        last = min(first + step, max_blocks)
        rows = table[order[bounds[first] : bounds[last]]]
        parts.append(np.add.reduceat(rows, bounds[first:last] - bounds[first], axis=0))
    return np.concatenate(parts)


def _block_draw(
    n_rows: int, rng: np.random.Generator, max_blocks: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The rows in random order and the bounds of ``max_blocks`` equal runs of it."""
    return rng.permutation(n_rows), np.linspace(0, n_rows, max_blocks + 1).astype(np.int64)


@dataclass(frozen=True)
class BootstrapBlocks:
    """The random blocks :func:`block_sums` would draw, for tables summed block by block.

    A caller that can add its per-episode rows straight into blocks (integer histogram
    counts: the order of a block's sum does not matter) never holds the (n_episodes, m)
    table; :func:`bootstrap_statistic_ci` given these blocks and the (n_blocks, m) block
    table returns what it returns for the per-episode table.

    Attributes
    ----------
    of_episode : ndarray of shape (n_episodes,), int64
        Block of each episode.
    n_blocks : int
    generator : numpy.random.Generator
        The draw's generator, past the draw: the resamples continue from it (so one
        bootstrap per ``BootstrapBlocks``).
    seed : int or None
    """

    of_episode: NDArray[np.int64]
    n_blocks: int
    generator: np.random.Generator
    seed: int | None


def bootstrap_blocks(
    n_episodes: int, *, rng: np.random.Generator | int = 0, max_blocks: int = MAX_BOOTSTRAP_UNITS
) -> BootstrapBlocks | None:
    """The blocks of :func:`block_sums` for ``n_episodes`` rows; None when there are none."""
    if n_episodes <= max_blocks:
        return None
    generator, seed = _generator(rng)
    order, bounds = _block_draw(n_episodes, generator, max_blocks)
    of_episode = np.empty(n_episodes, dtype=np.int64)
    of_episode[order] = np.repeat(np.arange(max_blocks, dtype=np.int64), np.diff(bounds))
    return BootstrapBlocks(of_episode, max_blocks, generator, seed)


def bootstrap_statistic_ci(
    per_episode_counts: NDArray,
    statistic_fn: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    *,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
    chunk_size: int | None = None,
    blocks: BootstrapBlocks | None = None,
) -> BootstrapCI:
    """Percentile bootstrap CI of a statistic of pooled per-episode sums (ratios, entropy).

    Above 2,000 episodes the rows are first summed into random blocks (:func:`block_sums`).
    Each resample pools the episodes' rows with their resample counts
    (``counts_matrix @ per_episode_counts``) and applies ``statistic_fn`` to the pooled
    rows; the estimate applies it to the plain sum over all episodes. With at most 12
    episodes the statistic is evaluated once per distinct resample (35 for 4 episodes),
    always on chunks of about 16 MB of pooled rows, so memory does not grow with
    ``n_resamples × m``.

    Parameters
    ----------
    per_episode_counts : ndarray of shape (n_episodes, m)
        Additive per-episode quantities (histogram counts, numerator/denominator pairs).
        float32 input keeps the product in single precision (exact for integer counts
        below 2**24).
    statistic_fn : callable
        Maps pooled rows of shape (n_rows, m) to shape (n_rows,) or (n_rows, k); must be
        vectorized over rows and must not warn.
    n_resamples, confidence, rng
        As in :func:`bootstrap_mean_ci`.
    chunk_size : int or None, default=None
        Resamples pooled per call of ``statistic_fn`` (None: ~16 MB of pooled rows); the
        draws and the result do not depend on it.
    blocks : BootstrapBlocks or None, default=None
        Given, ``per_episode_counts`` is already summed into these blocks ((n_blocks, m),
        from :func:`bootstrap_blocks` with this ``rng``; ``rng`` is then not read): the same
        result as the per-episode table, exactly so for integer counts.

    Returns
    -------
    BootstrapCI
        Scalars when ``statistic_fn`` returns (n_rows,), arrays of shape (k,) otherwise.
    """
    _check(n_resamples, confidence)
    counts = np.asarray(per_episode_counts)
    if counts.ndim != 2:
        raise OptionError(f"per_episode_counts must be (n_episodes, m); found {counts.shape}")
    if counts.dtype != np.float32:
        counts = counts.astype(np.float64)
    total = counts.sum(axis=0, dtype=np.float64)[None, :]
    estimate = np.asarray(statistic_fn(total), dtype=np.float64)
    if blocks is None:
        generator, seed = _generator(rng)
        n_episodes = counts.shape[0]
        counts = block_sums(counts, rng=generator)
    else:
        if counts.shape[0] != blocks.n_blocks:
            raise OptionError(
                f"expected a table of {blocks.n_blocks} block rows; found {counts.shape[0]}"
            )
        generator, seed, n_episodes = blocks.generator, blocks.seed, blocks.of_episode.size
    squeeze = estimate.ndim == 1
    estimate = estimate.reshape(1, -1)[0]
    weights = np.concatenate(
        list(resample_counts(counts.shape[0], n_resamples=n_resamples, rng=generator))
    )  # (n_resamples, <= 2000 rows): at most 16 MB
    if counts.shape[0] <= _FEW_ROWS:  # few episodes: many resamples repeat
        distinct, inverse = np.unique(weights, axis=0, return_inverse=True)
    else:  # repeats are rare (C(2n-1, n) > 10^6 distinct resamples): skip the sort
        distinct, inverse = weights, np.arange(weights.shape[0])
    rows_per_chunk = chunk_size or max(1, _POOLED_BYTES // (8 * max(counts.shape[1], 1)))
    values = []
    with one_blas_thread():  # thin products: threads only spin on a busy machine
        for start in range(0, distinct.shape[0], rows_per_chunk):  # chunks of resamples
            rows = distinct[start : start + rows_per_chunk].astype(counts.dtype, copy=False)
            pooled = rows @ counts
            values.append(np.asarray(statistic_fn(pooled)).reshape(pooled.shape[0], -1))
    samples = np.concatenate(values)[inverse.reshape(-1)]
    return _result(estimate, samples, n_episodes, squeeze=squeeze, confidence=confidence, seed=seed)
