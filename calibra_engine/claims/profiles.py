"""Reference profiles: the per-claim statistics of one audited dataset, as a profile document.

``calibra profile`` audits a reference dataset and writes :func:`build_profile`'s document to
``claims/profiles/<name>.json``; :mod:`calibra_engine.claims.evidence` then evaluates every
claim's falsification rule on those statistics. :func:`claim_statistics` and
:func:`episode_values` are also what ``certify`` and the predictor read from a report.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.claims.registry import PROFILE_SCHEMA_VERSION, ClaimSet
from calibra_engine.errors import ClaimError

if TYPE_CHECKING:
    from calibra_engine.batch import EpisodeBatch
    from calibra_engine.reports import DiagnosticReport

__all__ = ["build_profile", "claim_statistics", "data_fingerprint", "episode_values"]


def episode_values(report: DiagnosticReport, metric: str) -> NDArray[np.float64]:
    """Per-episode values of ``metric`` from ``report.per_episode``.

    Returns
    -------
    ndarray of shape (n_episodes,)
        NaN where the report has no value.

    Raises
    ------
    ClaimError
        The report has no such per-episode metric.
    """
    if metric in report.per_episode:
        return np.asarray(report.per_episode[metric], dtype=np.float64)
    known = ", ".join(sorted(report.per_episode))
    raise ClaimError(f"claim metric '{metric}' is not a per-episode metric of the report: {known}")


def _finite_or_none(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def claim_statistics(report: DiagnosticReport, claims: ClaimSet) -> dict[str, dict[str, Any]]:
    """The statistics every claim's falsification rule may read, measured on one report.

    ``flagged_episode_rate`` is the fraction of episodes carrying at least one flag that
    cites the claim; ``dataset_mean`` / ``ci95_low`` / ``ci95_high`` come from the report's
    dataset-level metric (the per-episode mean, without a CI, when the report has none).
    ``threshold`` records the claim threshold in force, so a later threshold change marks
    the profile stale instead of silently reusing it.
    """
    n_episodes = len(report.episodes)
    out: dict[str, dict[str, Any]] = {}
    for claim in claims:
        n_flagged = sum(any(f.claim == claim.id for f in e.flags) for e in report.episodes)
        summary = report.metrics.get(claim.metric)
        if summary is not None:
            mean, (low, high) = summary.value, summary.ci95
        else:
            values = episode_values(report, claim.metric)
            finite = values[np.isfinite(values)]
            mean, low, high = (float(finite.mean()) if finite.size else None), None, None
        out[claim.id] = {
            "metric": claim.metric,
            "threshold": claim.threshold,
            "n_episodes": n_episodes,
            "n_flagged": int(n_flagged),
            "flagged_episode_rate": n_flagged / n_episodes if n_episodes else None,
            "dataset_mean": _finite_or_none(mean),
            "ci95_low": _finite_or_none(low),
            "ci95_high": _finite_or_none(high),
        }
    return out


def data_fingerprint(batch: EpisodeBatch) -> str:
    """``sha256:<hex>`` over the batch's offsets, actions, states and timestamps."""
    import hashlib

    digest = hashlib.sha256()
    for array in (batch.offsets, batch.action, batch.state, batch.timestamp_s):
        if array is not None:
            digest.update(str((array.dtype.str, array.shape)).encode())
            digest.update(np.ascontiguousarray(array).tobytes())
    return f"sha256:{digest.hexdigest()}"


def build_profile(
    batch: EpisodeBatch,
    report: DiagnosticReport,
    claims: ClaimSet,
    *,
    name: str,
    dataset_class: str = "real",
    control: str = "position",
    source_path: str | None = None,
) -> dict[str, Any]:
    """The JSON document of a reference profile (what ``calibra profile`` writes).

    Parameters
    ----------
    batch : EpisodeBatch
        The loaded dataset (for facts and the data fingerprint).
    report : DiagnosticReport
        Its audit report (with dataset-level metrics).
    claims : ClaimSet
        Claims whose statistics to record.
    name : str
        Profile name (file ``claims/profiles/<name>.json``).
    dataset_class : {"real", "sim", "scripted"}, default="real"
    control : {"position", "velocity"}, default="position"
    source_path : str, optional
        Path to record (relative to the shared datasets when profiling those).
    """
    from calibra_engine import __version__

    dataset = {
        "n_episodes": int(batch.n_episodes),
        "n_steps": int(batch.n_steps),
        "fps_hz": batch.fps_hz,
        "timestamps_synthesized": bool(batch.timestamps_synthesized),
        "n_action_dims": int(batch.action.shape[1]),
        "n_state_dims": 0 if batch.state is None else int(batch.state.shape[1]),
        "verdicts": report.verdict_counts(),
        "warnings": list(batch.warnings),
    }
    return {
        "schema_version": PROFILE_SCHEMA_VERSION,
        "name": name,
        "dataset_class": dataset_class,
        "control": control,
        "calibra_version": __version__,
        "data_fingerprint": data_fingerprint(batch),
        "source": {
            "format": batch.source.format,
            "version": batch.source.version,
            "path": source_path if source_path is not None else batch.source.path,
        },
        "dataset": dataset,
        "metrics": {k: m.to_dict() for k, m in report.metrics.items()},
        "claim_statistics": claim_statistics(report, claims),
        "seed": report.seed,
    }
