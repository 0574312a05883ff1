"""Evidence evaluation, confidence cut points and the ratio rule."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from calibra_engine.claims import ClaimSet, Profile, load_claims, load_profiles
from calibra_engine.claims.evidence import (
    check_ratio_rule,
    claim_evidence,
    confidence_from_counts,
    evaluate_claim,
)
from calibra_engine.claims.profiles import claim_statistics
from calibra_engine.errors import ClaimError
from tests.predict.synthetic import clean_values, make_report


@pytest.mark.parametrize(
    ("n_supports", "n_contradicts", "name"),
    [
        (0, 0, "NOT VALIDATED"),
        (1, 0, "LOW"),  # effective 1
        (2, 0, "LOW"),
        (3, 0, "MEDIUM"),  # effective 3
        (4, 0, "MEDIUM"),
        (5, 0, "HIGH"),  # effective 5
        (7, 0, "HIGH"),
        (8, 0, "STRONG"),  # effective 8
        (11, 0, "STRONG"),
        (2, 1, "NOT VALIDATED"),  # effective 2 - 2 = 0
        (3, 1, "LOW"),  # effective 1
        (11, 1, "LOW"),  # effective 9 but contradicted: capped at LOW
        (0, 3, "NOT VALIDATED"),  # effective -6
    ],
)
def test_confidence_cut_points(n_supports, n_contradicts, name):
    confidence = confidence_from_counts(n_supports, n_contradicts)
    assert confidence.name == name
    assert confidence.is_contradicted == (n_contradicts > 0)


def _profile(name: str, **changes) -> Profile:
    claims = load_claims()
    stats = {
        c.id: {"threshold": c.threshold, "flagged_episode_rate": 0.05, "dataset_mean": 0.0}
        for c in claims
    }
    base = Profile(
        name=name,
        dataset_class="real",
        control="position",
        data_fingerprint=f"sha256:{name}",
        dataset={"n_episodes": 20, "n_steps": 4000, "timestamps_synthesized": False},
        metrics={},
        claim_statistics=stats,
        calibra_version="0.1.0",
        source={},
    )
    return replace(base, **changes)


def test_rule_supports_and_contradicts_on_the_named_statistic():
    claim = load_claims().by_id("temporal.jitter_cv")  # flagged_episode_rate <= 0.1
    assert evaluate_claim(claim, _profile("a")).outcome == "supports"
    stats = dict(_profile("b").claim_statistics)
    stats[claim.id] = {"threshold": claim.threshold, "flagged_episode_rate": 0.25}
    evidence = evaluate_claim(claim, _profile("b", claim_statistics=stats))
    assert evidence.outcome == "contradicts"
    assert evidence.value == 0.25
    assert "0.25 <= 0.1 FAILS" in evidence.reason


def test_rule_not_applicable_cases():
    claims = load_claims()
    jitter = claims.by_id("temporal.jitter_cv")  # applies_if real/sim, measured timestamps
    truncated = claims.by_id("task.truncated")  # applies_if min_episodes 5
    scripted = _profile("s", dataset_class="scripted")
    assert evaluate_claim(jitter, scripted).outcome == "not_applicable"
    synthesized = _profile("t", dataset={"n_episodes": 20, "timestamps_synthesized": True})
    evidence = evaluate_claim(jitter, synthesized)
    assert evidence.outcome == "not_applicable"
    assert "timestamps_synthesized" in evidence.reason
    tiny = _profile("u", dataset={"n_episodes": 4, "timestamps_synthesized": False})
    assert "needs >= 5 episodes" in evaluate_claim(truncated, tiny).reason
    assert evaluate_claim(jitter, tiny).outcome == "supports"


def test_stale_profile_threshold_is_not_counted():
    claim = load_claims().by_id("faults.frozen_rate")
    stats = dict(_profile("x").claim_statistics)
    stats[claim.id] = {"threshold": 0.5, "flagged_episode_rate": 0.0}
    evidence = evaluate_claim(claim, _profile("x", claim_statistics=stats))
    assert evidence.outcome == "not_applicable"
    assert "re-run calibra profile" in evidence.reason


def test_claim_evidence_counts():
    claims = load_claims()
    profiles = [_profile(f"p{i}") for i in range(5)]
    evidence = claim_evidence(claims, profiles)["faults.zeroed_rate"]
    assert (evidence.confidence.n_supports, evidence.confidence.n_contradicts) == (5, 0)
    assert evidence.confidence.name == "HIGH"


def test_ratio_rule():
    claims = load_claims()
    eleven = [_profile(f"p{i}") for i in range(11)]
    assert check_ratio_rule(claims, eleven) == {"n_claims": 11, "n_reference_datasets": 11}
    with pytest.raises(ClaimError, match="11 active claims but only 10 distinct"):
        check_ratio_rule(claims, eleven[:10])
    # a copied profile (same data fingerprint) does not count twice
    copies = [*eleven[:10], replace(eleven[0], name="copy")]
    with pytest.raises(ClaimError, match="only 10 distinct"):
        check_ratio_rule(claims, copies)
    assert check_ratio_rule(ClaimSet(claims.claims[:1], ()), eleven[:1])["n_claims"] == 1


def test_committed_registry_obeys_the_ratio_rule_and_profiles_are_current():
    # CI: active claims <= profiled reference datasets, and every profile was measured
    # with the thresholds the claims have now (a threshold change needs new profiles)
    claims = load_claims()
    profiles = load_profiles()
    ratio = check_ratio_rule(claims, profiles)
    assert ratio["n_claims"] <= ratio["n_reference_datasets"]
    for profile in profiles:
        for claim in claims:
            stats = profile.claim_statistics.get(claim.id)
            assert stats is not None, f"{profile.name} lacks {claim.id}: re-run calibra profile"
            assert stats["threshold"] == claim.threshold, f"{profile.name}/{claim.id} is stale"
    evidence = claim_evidence(claims, profiles)
    assert all(len(e.evidence) == len(profiles) for e in evidence.values())


def test_malformed_profile_names_file_and_field(tmp_path: Path):
    document = {"schema_version": "1.0", "name": "x", "dataset_class": "real"}
    (tmp_path / "broken.json").write_text(json.dumps(document))
    with pytest.raises(ClaimError, match=r"broken\.json: field 'control'"):
        load_profiles(tmp_path)
    document |= {"control": "position", "data_fingerprint": "sha256:0", "calibra_version": ""}
    document |= {"source": {}, "dataset": {}, "metrics": {}, "claim_statistics": []}
    (tmp_path / "broken.json").write_text(json.dumps(document))
    with pytest.raises(ClaimError, match=r"field 'claim_statistics': expected dict, found list"):
        load_profiles(tmp_path)


def test_claim_statistics_from_flags():
    values = clean_values(4)
    values["frozen_rate"] = [0.0, 0.5, 0.2, 0.0]  # threshold 0.1: episodes 1 and 2 flagged
    stats = claim_statistics(make_report(values), load_claims())
    frozen = stats["faults.frozen_rate"]
    assert frozen["n_flagged"] == 2
    assert frozen["flagged_episode_rate"] == 0.5
    assert frozen["dataset_mean"] == pytest.approx(0.175)  # (0.5 + 0.2) / 4
    assert frozen["threshold"] == 0.1
    assert stats["temporal.jitter_cv"]["flagged_episode_rate"] == 0.0


def test_smoke_test_sized_episodes_are_not_evidence_for_episode_structure_claims():
    claim = load_claims().by_id("task.idle_rate")
    tiny = _profile("tiny", dataset={"n_episodes": 4, "n_steps": 16})
    evidence = evaluate_claim(claim, tiny)
    assert evidence.outcome == "not_applicable"
    assert "20 steps on average" in evidence.reason


def test_frozen_commands_count_only_under_position_control():
    claim = load_claims().by_id("faults.frozen_rate")
    assert evaluate_claim(claim, _profile("pos")).outcome == "supports"
    velocity = evaluate_claim(claim, _profile("vel", control="velocity"))
    assert velocity.outcome == "not_applicable"
    assert "control" in velocity.reason
