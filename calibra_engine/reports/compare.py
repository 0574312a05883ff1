"""Compare two audited datasets: per-metric differences with a bootstrap CI of the difference."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibra_engine.reports import DiagnosticReport

__all__ = ["MetricDifference", "compare_reports"]

# per-episode columns that are identifiers or counts of the same thing as a rate
_SKIPPED = frozenset({"is_flagged"})


@dataclass(frozen=True)
class MetricDifference:
    """``mean(B) - mean(A)`` of one per-episode metric with its 95% bootstrap CI.

    ``significant`` is True when the CI excludes zero.
    """

    metric: str
    axis: str
    unit: str
    mean_a: float
    mean_b: float
    difference: float
    ci95: tuple[float, float]
    n_episodes_a: int
    n_episodes_b: int

    @property
    def significant(self) -> bool:
        """The 95% CI of the difference excludes 0."""
        low, high = self.ci95
        return math.isfinite(low) and math.isfinite(high) and (low > 0 or high < 0)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (NaN as null)."""

        def number(value: float) -> float | None:
            return value if math.isfinite(value) else None

        return {
            "metric": self.metric,
            "axis": self.axis,
            "unit": self.unit,
            "mean_a": number(self.mean_a),
            "mean_b": number(self.mean_b),
            "difference": number(self.difference),
            "ci95": [number(self.ci95[0]), number(self.ci95[1])],
            "significant": self.significant,
            "n_episodes_a": self.n_episodes_a,
            "n_episodes_b": self.n_episodes_b,
        }


def _axis_unit(report: DiagnosticReport, metric: str) -> tuple[str, str]:
    summary = report.metrics.get(metric)
    return (summary.axis, summary.unit) if summary is not None else ("", "")


def compare_reports(
    report_a: DiagnosticReport,
    report_b: DiagnosticReport,
    *,
    n_resamples: int = 1000,
    rng: int = 0,
) -> list[MetricDifference]:
    """Difference ``B - A`` of every per-episode metric both reports have.

    The episodes of A and of B are resampled independently (percentile bootstrap,
    :func:`calibra_engine.stats.bootstrap_diff_ci`); episodes without a finite value are
    excluded from their metric.

    Parameters
    ----------
    report_a, report_b : DiagnosticReport
    n_resamples : int, default=1000
    rng : int, default=0
        Seed.

    Returns
    -------
    list of MetricDifference
        Sorted by metric name; metrics with no finite value on one side have NaN fields.

    Raises
    ------
    OptionError
        ``n_resamples`` < 1.
    """
    from calibra_engine.stats import bootstrap_diff_ci

    names = sorted((set(report_a.per_episode) & set(report_b.per_episode)) - _SKIPPED)
    if not names:
        return []
    a = np.column_stack([np.asarray(report_a.per_episode[n], dtype=np.float64) for n in names])
    b = np.column_stack([np.asarray(report_b.per_episode[n], dtype=np.float64) for n in names])
    # bootstrap_diff_ci gives mean(first) - mean(second): pass B first for B - A
    ci = bootstrap_diff_ci(b, a, n_resamples=n_resamples, rng=rng)
    finite_a, finite_b = np.isfinite(a), np.isfinite(b)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_a = np.where(finite_a, a, 0).sum(axis=0) / finite_a.sum(axis=0)
        mean_b = np.where(finite_b, b, 0).sum(axis=0) / finite_b.sum(axis=0)
    out = []
    for j, name in enumerate(names):
        axis, unit = _axis_unit(report_a, name)
        out.append(
            MetricDifference(
                metric=name,
                axis=axis,
                unit=unit,
                mean_a=float(mean_a[j]),
                mean_b=float(mean_b[j]),
                difference=float(mean_b[j] - mean_a[j]),
                ci95=(float(ci.low[j]), float(ci.high[j])),
                n_episodes_a=int(finite_a[:, j].sum()),
                n_episodes_b=int(finite_b[:, j].sum()),
            )
        )
    return out
