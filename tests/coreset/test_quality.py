"""Stage-1 quality filter and quality scores on hand-built audit reports."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.audit.verdicts import FLAG_KIND
from calibra_engine.coreset.quality import (
    BENIGN_KINDS,
    POISON_KINDS,
    filter_reason,
    quality_filter,
    quality_scores,
)
from calibra_engine.reports import DiagnosticReport, EpisodeResult, Flag


def flag(kind: str, severity: str, claim: str, episode: int = 0) -> Flag:
    return Flag(kind, episode, severity, 1.0, 0.5, claim, f"{kind} message")


def episode(index: int, verdict: str, *flags: Flag) -> EpisodeResult:
    return EpisodeResult(index, 100, verdict, tuple(flags))


def report(episodes: list[EpisodeResult], **per_episode: list[float]) -> DiagnosticReport:
    values = {k: np.asarray(v, dtype=np.float64) for k, v in per_episode.items()}
    return DiagnosticReport(dataset={}, metrics={}, episodes=episodes, per_episode=values)


def test_fail_is_always_rejected_with_only_its_fail_flags():
    e = episode(
        7,
        "FAIL",
        flag("frozen_block", "FAIL", "faults.frozen_rate"),
        flag("idle", "WARN", "task.idle_rate"),
    )
    assert filter_reason(e) == "FAIL: frozen_block (faults.frozen_rate)"


def test_warn_is_rejected_only_for_poisoning_flags():
    poison = episode(
        1,
        "WARN",
        flag("idle", "WARN", "task.idle_rate"),
        flag("near_duplicate", "WARN", "faults.near_duplicate_distance"),
        flag("jerk_spikes", "WARN", "smoothness.jerk_spike_rate"),
    )
    benign = episode(2, "WARN", flag("idle", "WARN", "task.idle_rate"))
    rejected = quality_filter(report([episode(0, "PASS"), poison, benign]))
    assert rejected == {
        1: "WARN: near_duplicate (faults.near_duplicate_distance); "
        "WARN: jerk_spikes (smoothness.jerk_spike_rate)"
    }


def test_short_episodes_are_rejected_as_possible_truncations():
    e = episode(3, "WARN", flag("short_episode", "WARN", "task.short_episode"))
    assert filter_reason(e) == "WARN: short_episode (task.short_episode)"


def test_every_audit_flag_kind_is_classified():
    kinds = set(FLAG_KIND.values())
    assert kinds == POISON_KINDS | BENIGN_KINDS
    assert not POISON_KINDS & BENIGN_KINDS


def test_quality_scores_are_mean_percentile_ranks():
    # jerk_spike_rate ranks 0, 0.5, 1 (worse is larger); ldlj -1, -2, -3 ranks (sign -1)
    # 0, 0.5, 1 as well -> badness 0, .5, 1 -> scores 1, 0.5, 0
    r = report(
        [episode(i, "PASS") for i in range(3)],
        jerk_spike_rate=[0.0, 0.1, 0.2],
        ldlj=[-1.0, -2.0, -3.0],
    )
    np.testing.assert_allclose(quality_scores(r), [1.0, 0.5, 0.0])


def test_quality_scores_treat_nan_and_ties_as_neutral():
    # idle_rate ties -> every rank 0.5; ldlj NaN for episode 1 -> 0.5; ldlj -1 vs -3 ranks
    # 0 and 1 -> badness (0.5+0)/2, (0.5+0.5)/2, (0.5+1)/2
    r = report(
        [episode(i, "PASS") for i in range(3)],
        idle_rate=[0.1, 0.1, 0.1],
        ldlj=[-1.0, np.nan, -3.0],
    )
    np.testing.assert_allclose(quality_scores(r), [0.75, 0.5, 0.25])


def test_quality_scores_without_metrics_are_one_half():
    r = report([episode(0, "PASS"), episode(1, "PASS")])
    assert quality_scores(r).tolist() == pytest.approx([0.5, 0.5])
