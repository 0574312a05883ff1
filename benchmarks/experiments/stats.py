"""Paired statistics over seeds: improvement over a baseline with bootstrap and t intervals.

Each seed is one paired unit (same held-out split, same pool, same initial weights for every
method), so a method is compared with the baseline seed by seed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import stats as scipy_stats

N_RESAMPLES = 10_000


def mean_ci(values: NDArray[np.float64], *, seed: int = 0) -> dict:
    """Mean with a 95 % percentile-bootstrap CI and a Student-t CI over the units.

    Returns ``{"mean", "ci95_bootstrap": [lo, hi], "ci95_t": [lo, hi], "p_value_t", "n"}``;
    ``p_value_t`` is the two-sided one-sample t-test of mean = 0 (NaN for fewer than 2 units
    or zero spread).
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.size
    mean = float(values.mean()) if n else float("nan")
    if n < 2:
        return {"mean": mean, "ci95_bootstrap": [mean, mean], "ci95_t": [mean, mean],
                "p_value_t": float("nan"), "n": n}  # fmt: skip
    rng = np.random.default_rng(seed)
    resampled = values[rng.integers(0, n, size=(N_RESAMPLES, n))].mean(axis=1)
    lo, hi = np.percentile(resampled, [2.5, 97.5])
    sem = values.std(ddof=1) / np.sqrt(n)
    half = float(scipy_stats.t.ppf(0.975, n - 1) * sem)
    if sem > 0:
        p_value = float(2 * scipy_stats.t.sf(abs(mean) / sem, n - 1))
    else:
        p_value = 0.0 if mean != 0 else 1.0
    return {
        "mean": mean,
        "ci95_bootstrap": [float(lo), float(hi)],
        "ci95_t": [mean - half, mean + half],
        "p_value_t": p_value,
        "n": n,
    }


def improvement_pct(method: NDArray[np.float64], baseline: NDArray[np.float64]) -> NDArray:
    """Per-unit relative error reduction in percent: 100 · (baseline − method) / baseline."""
    method = np.asarray(method, dtype=np.float64)
    baseline = np.asarray(baseline, dtype=np.float64)
    return 100.0 * (baseline - method) / baseline


def paired_improvement(
    method: NDArray[np.float64], baseline: NDArray[np.float64], *, seed: int = 0
) -> dict:
    """:func:`mean_ci` of :func:`improvement_pct` (positive = lower error than the baseline)."""
    return mean_ci(improvement_pct(method, baseline), seed=seed)


def paired_difference(
    method: NDArray[np.float64], baseline: NDArray[np.float64], *, seed: int = 0
) -> dict:
    """:func:`mean_ci` of the per-unit difference method − baseline (e.g. success rates)."""
    return mean_ci(np.asarray(method, float) - np.asarray(baseline, float), seed=seed)
