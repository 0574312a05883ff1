"""Reports: the audit result as data and its renderings.

:mod:`~calibra_engine.reports.report` holds :class:`DiagnosticReport` (versioned JSON,
Markdown, CSV; its public names are re-exported here), :mod:`~calibra_engine.reports.html`
the self-contained HTML page and :mod:`~calibra_engine.reports.compare` the per-metric
difference of two reports.
"""

from calibra_engine.reports.report import (
    SCHEMA_VERSION,
    VERDICT_RANK,
    DiagnosticReport,
    EpisodeResult,
    Flag,
    MetricSummary,
    worst_episodes,
)

__all__ = [
    "SCHEMA_VERSION",
    "VERDICT_RANK",
    "DiagnosticReport",
    "EpisodeResult",
    "Flag",
    "MetricSummary",
    "worst_episodes",
]
