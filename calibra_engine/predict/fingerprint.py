"""Diagnostic fingerprint of a report: what the outcome store compares datasets by.

One value per claim: the fraction of episodes the claim flags (at the claim's own
threshold, so it does not depend on the policy), plus ``flagged_rate``, the fraction of
episodes with any flag. Every value is a rate in [0, 1].
"""

from __future__ import annotations

from calibra_engine.claims import ClaimSet
from calibra_engine.reports import DiagnosticReport

__all__ = ["FINGERPRINT_VERSION", "diagnostic_fingerprint"]

FINGERPRINT_VERSION = "1"


def diagnostic_fingerprint(report: DiagnosticReport, claims: ClaimSet) -> dict[str, float]:
    """``{claim id: flagged episode rate, ..., "flagged_rate": any-flag rate}``.

    Returns
    -------
    dict of str to float
        Rates in [0, 1]; all zero for a report without episodes.
    """
    n_episodes = len(report.episodes)
    if n_episodes == 0:
        return {**{c.id: 0.0 for c in claims}, "flagged_rate": 0.0}
    cited = [{f.claim for f in e.flags} for e in report.episodes]
    fingerprint = {c.id: sum(c.id in s for s in cited) / n_episodes for c in claims}
    fingerprint["flagged_rate"] = sum(bool(s) for s in cited) / n_episodes
    return fingerprint
