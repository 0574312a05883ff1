"""Per-episode quantiles of scales.py against a plain per-episode loop (bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.metrics.scales import episode_quantile


def _naive(values: np.ndarray, offsets: np.ndarray, q: float) -> np.ndarray:
    """Per episode and dim: the floor(q (c - 1))-th smallest finite value, key-rounded."""
    values = values.reshape(values.shape[0], -1).astype(np.float64)
    values = np.where(np.isfinite(values), values, np.nan)
    with np.errstate(all="ignore"):
        low = np.fmin.reduce(values, axis=0)
        span = np.fmax.reduce(values, axis=0) - low
    low = np.where(np.isfinite(low), low, 0.0)
    span = np.where(np.isfinite(span) & (span > 0), span, 1.0)
    out = np.full((offsets.size - 1, values.shape[1]), np.nan)
    for e in range(offsets.size - 1):
        for j in range(values.shape[1]):
            finite = np.sort(values[offsets[e] : offsets[e + 1], j])
            finite = finite[np.isfinite(finite)]
            if finite.size:
                v = finite[int(np.floor(q * (finite.size - 1)))]
                key = (v - low[j]) * (0.5 / span[j]) + float(e)
                out[e, j] = low[j] + 2.0 * (key - float(e)) * span[j]
    return out


@pytest.mark.parametrize("seed", range(40))
def test_episode_quantile_matches_a_per_episode_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_episodes = int(rng.integers(1, 30))
    if seed % 3:
        lengths = rng.integers(0 if seed % 5 == 0 else 1, 40, n_episodes)
    else:
        lengths = np.full(n_episodes, int(rng.integers(1, 40)))
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    values = rng.normal(size=(int(offsets[-1]), int(rng.integers(1, 5))))
    values *= 10 ** rng.uniform(-6, 6)
    if seed % 2:
        values = np.round(values, 1)  # ties
    if seed % 4 == 1:
        values[rng.random(values.shape) < 0.3] = np.nan
    if seed % 7 == 2:
        values[rng.random(values.shape) < 0.1] = np.inf
        values[rng.random(values.shape) < 0.1] = -np.inf
    if seed % 6 == 3:
        values[:, -1] = np.nan  # an all-NaN dim
    if seed % 8 == 5:
        values = values.astype(np.float32)
    quantiles = (0.0, 0.05, 0.5, 0.95, 1.0)
    got = episode_quantile(values, offsets, quantiles)
    for q, found in zip(quantiles, got, strict=True):
        np.testing.assert_array_equal(found, _naive(values, offsets, q))
    np.testing.assert_array_equal(episode_quantile(values, offsets, 0.5), got[2])


def test_episode_quantile_of_a_1d_column_is_n_by_1() -> None:
    offsets = np.array([0, 3, 5])
    out = episode_quantile(np.array([3.0, 1.0, 2.0, np.nan, 7.0]), offsets, 0.5)
    assert out.shape == (2, 1)
    np.testing.assert_allclose(out[:, 0], [2.0, 7.0], rtol=1e-12)
