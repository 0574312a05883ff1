"""Hand-built DiagnosticReports for predictor and evidence tests."""

from __future__ import annotations

import numpy as np

from calibra_engine.claims import load_claims
from calibra_engine.reports import DiagnosticReport, EpisodeResult, Flag, MetricSummary


def make_report(
    per_episode: dict[str, list[float]], *, path: str = "synthetic"
) -> DiagnosticReport:
    """A report whose flags follow the registry's claims exactly (value past threshold)."""
    claims = load_claims()
    n = len(next(iter(per_episode.values())))
    values = {k: np.asarray(v, dtype=np.float64) for k, v in per_episode.items()}
    episodes = []
    for i in range(n):
        flags = []
        for claim in claims:
            if claim.metric in values and claim.exceeds(values[claim.metric][i]):
                flags.append(
                    Flag(
                        claim.metric,
                        i,
                        claim.severity,
                        float(values[claim.metric][i]),
                        claim.threshold,
                        claim.id,
                        "synthetic",
                    )
                )
        verdict = "WARN" if flags else "PASS"
        episodes.append(EpisodeResult(i, 100, verdict, tuple(flags)))
    metrics = {
        k: MetricSummary(
            k, float(np.nanmean(v)), (float(np.nanmin(v)), float(np.nanmax(v))), "", ""
        )
        for k, v in values.items()
    }
    return DiagnosticReport(
        dataset={"path": path, "format": "synthetic", "episodes": n, "steps": 100 * n},
        metrics=metrics,
        episodes=episodes,
        per_episode=values,
    )


def clean_values(n: int) -> dict[str, list[float]]:
    """Per-episode values of every claim metric, all inside their thresholds."""
    return {
        "jitter_cv": [0.0] * n,
        "n_missing_steps": [0.0] * n,
        "jerk_spike_rate": [0.0] * n,
        "velocity_discontinuity_rate": [0.0] * n,
        "idle_rate": [0.0] * n,
        "short_episode": [0.0] * n,
        "truncated": [0.0] * n,
        "frozen_rate": [0.0] * n,
        "zeroed_rate": [0.0] * n,
        "n_dead_dims": [0.0] * n,
        "near_duplicate_distance": [1.0] * n,
    }
