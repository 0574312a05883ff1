"""Stage 1 of coreset selection: the quality filter and a per-episode quality score.

The filter reads the audit's verdicts, whose thresholds live in ``claims/`` and are
length-unbiased (pooled dataset scales; tested in ``tests/real/test_detection_quality.py``):

* every **FAIL** episode is rejected;
* a **WARN** episode is rejected when one of its flags is a fault that poisons training
  (``POISON_KINDS``: duplicates over-weight one demonstration; frozen or zeroed blocks,
  NaN/inf, dead dimensions and jerk spikes teach the policy to reproduce sensor or
  teleoperation glitches; truncated episodes teach it to stop early, and a
  ``short_episode`` (length below Q1 − 1.5·IQR) is treated as one, because where end
  states vary the truncation check cannot confirm it (G1: every injected truncation is
  flagged short, few are flagged truncated); dropped frames, jitter and backwards clocks
  misalign action chunks with time);
* a WARN episode whose flags are all benign (``idle``: trim it instead;
  ``velocity_discontinuity``: a fast but real correction) is kept;
* optionally (``ldlj_policy``), an episode whose LDLJ is below the policy's threshold in the
  ``smoothness.ldlj`` claim is rejected too (ACT -16.9 ... Diffusion -19.7: the seed's
  policy-conditioned smoothness; docs/predict.md). The criterion is opt-in because that
  claim is inactive (ratio rule) and LDLJ depends on the sampling rate.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.stats import rankdata

from calibra_engine.audit.registry import BENIGN_KINDS, POISON_KINDS
from calibra_engine.reports import DiagnosticReport, EpisodeResult

__all__ = [
    "BENIGN_KINDS",
    "LDLJ_CLAIM",
    "POISON_KINDS",
    "QUALITY_METRICS",
    "filter_reason",
    "ldlj_rejections",
    "quality_filter",
    "quality_scores",
]

LDLJ_CLAIM = "smoothness.ldlj"


# metric -> +1 when larger is worse, -1 when larger is better (LDLJ: closer to 0 is smoother)
QUALITY_METRICS = {
    "jerk_spike_rate": 1,
    "velocity_discontinuity_rate": 1,
    "dropout_rate": 1,
    "jitter_cv": 1,
    "frozen_rate": 1,
    "zeroed_rate": 1,
    "idle_rate": 1,
    "ldlj": -1,
}


def filter_reason(episode: EpisodeResult, *, poison_kinds: frozenset[str] = POISON_KINDS) -> str:
    """Why stage 1 rejects ``episode``, or ``""`` when it passes.

    The reason lists the rejecting flags as ``"FAIL: frozen_block (faults.frozen_rate)"``,
    joined by ``"; "`` (FAIL flags first, as the audit sorts them).
    """
    if episode.verdict == "PASS":
        return ""
    if episode.verdict == "FAIL":
        rejecting = [f for f in episode.flags if f.severity == "FAIL"]
    else:
        rejecting = [f for f in episode.flags if f.kind in poison_kinds]
    return "; ".join(f"{f.severity}: {f.kind} ({f.claim})" for f in rejecting)


def ldlj_rejections(
    report: DiagnosticReport, policy: str, *, claims: object = None
) -> dict[int, str]:
    """Episodes whose LDLJ is below ``policy``'s threshold in the ``smoothness.ldlj`` claim.

    Parameters
    ----------
    report : DiagnosticReport
        Audit with the per-episode ``ldlj`` (median over 2 s windows; NaN never rejects).
    policy : {"act", "diffusion", "bc-mlp", "vla"}
    claims : ClaimSet, optional
        Where to read the claim; default the registry, retired claims included (the
        criterion is asked for explicitly).

    Returns
    -------
    dict of int to str
        Position -> ``"ldlj: -17.20 < -16.9 (smoothness.ldlj, act)"``.

    Raises
    ------
    OptionError
        Unknown policy.
    ClaimError
        No ``smoothness.ldlj`` claim in the registry.
    """
    from calibra_engine.claims import load_claims
    from calibra_engine.predict.rubric import check_policy, policy_threshold

    check_policy(policy)
    claims = load_claims(include_retired=True) if claims is None else claims
    claim = claims.by_id(LDLJ_CLAIM)
    threshold = policy_threshold(claim, policy)
    values = np.asarray(report.per_episode.get("ldlj", []), dtype=np.float64)
    with np.errstate(invalid="ignore"):
        below = np.flatnonzero(values < threshold)
    return {
        int(p): f"ldlj: {values[p]:.2f} < {threshold:g} ({LDLJ_CLAIM}, {policy})"
        for p in below.tolist()
    }


def quality_filter(
    report: DiagnosticReport,
    *,
    poison_kinds: frozenset[str] = POISON_KINDS,
    ldlj_policy: str | None = None,
) -> dict[int, str]:
    """Episodes rejected by stage 1, as ``{episode_position: reason}``.

    Parameters
    ----------
    report : DiagnosticReport
        Audit of the dataset (``report.episodes`` in episode-position order).
    poison_kinds : frozenset of str, default=POISON_KINDS
        WARN flag kinds that reject an episode.
    ldlj_policy : str, optional
        Also reject episodes past this policy's LDLJ threshold (:func:`ldlj_rejections`).

    Returns
    -------
    dict of int to str
        Position -> reason (see :func:`filter_reason`; an LDLJ reason is appended with
        ``"; "``); positions in ascending order.
    """
    rejected = {}
    for position, episode in enumerate(report.episodes):
        reason = filter_reason(episode, poison_kinds=poison_kinds)
        if reason:
            rejected[position] = reason
    if ldlj_policy is not None:
        for position, reason in ldlj_rejections(report, ldlj_policy).items():
            rejected[position] = "; ".join(r for r in (rejected.get(position), reason) if r)
        rejected = dict(sorted(rejected.items()))
    return rejected


def quality_scores(report: DiagnosticReport) -> NDArray[np.float64]:
    """Per-episode quality in [0, 1] (1 best): mean percentile rank over ``QUALITY_METRICS``.

    Each metric is ranked across episodes (ties share their mean rank; scipy
    ``rankdata``), mapped to a badness in [0, 1] with 1 the worst episode, and the score
    is 1 minus the mean badness. Ranks make the score scale-free and insensitive to a few
    extreme values; a NaN metric value (e.g. LDLJ of a too-short episode) counts as the
    median (badness 0.5). Metrics absent from the report are skipped; with none, every
    score is 0.5.

    Parameters
    ----------
    report : DiagnosticReport

    Returns
    -------
    ndarray of shape (n_episodes,)
    """
    n = len(report.episodes)
    badness = []
    for name, sign in QUALITY_METRICS.items():
        values = report.per_episode.get(name)
        if values is None or n < 2:
            continue
        values = np.asarray(values, dtype=np.float64) * sign
        finite = np.isfinite(values)
        rank = np.full(n, 0.5)
        if finite.sum() >= 2:
            ranks = rankdata(values[finite])  # 1..m, average for ties
            rank[finite] = (ranks - 1.0) / (finite.sum() - 1.0)
        badness.append(rank)
    if not badness:
        return np.full(n, 0.5)
    return 1.0 - np.mean(badness, axis=0)
