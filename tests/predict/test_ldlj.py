"""Policy-conditioned smoothness (issue #14 item 1): the LDLJ claim, its per-policy rubric
penalties, the opt-in stage-1 criterion, and its evidence on the reference datasets."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.claims import claims_dir, load_claims, load_profiles
from calibra_engine.claims.evidence import check_ratio_rule
from calibra_engine.coreset.quality import ldlj_rejections, quality_filter
from calibra_engine.predict.rubric import policy_threshold, score_rubric
from tests.conftest import shared_dataset
from tests.predict.synthetic import clean_values, make_report

LDLJ = "smoothness.ldlj"
POLICY_ORDER = ("act", "bc-mlp", "vla", "diffusion")  # most to least sensitive (seed paper)
MULTIPLE = {"act": 2, "bc-mlp": 3, "vla": 4, "diffusion": 8}  # jerk amplitude multiples
ANCHOR = -15.5  # jerkiest clean reference episode (g1_inspire_lerobot: -15.46), rounded


def _claim():
    return load_claims(include_retired=True).by_id(LDLJ)


def test_thresholds_follow_the_documented_derivation_and_the_seed_order():
    claim = _claim()
    assert claim.direction == "min"  # higher LDLJ (closer to 0) is smoother: flag below
    for policy, m in MULTIPLE.items():
        assert policy_threshold(claim, policy) == pytest.approx(ANCHOR - 2 * math.log(m), abs=0.06)
    thresholds = [policy_threshold(claim, p) for p in POLICY_ORDER]
    assert thresholds == sorted(thresholds, reverse=True)  # ACT flags first
    weights = [claim.policy_penalties["per_policy"][p]["weight"] for p in POLICY_ORDER]
    assert weights == sorted(weights, reverse=True)
    assert claim.threshold == pytest.approx(ANCHOR - 2 * math.log(4), abs=0.06)
    assert claim.fail_threshold == pytest.approx(ANCHOR - 2 * math.log(16), abs=0.06)


def test_the_shipped_registry_keeps_the_ratio_rule():
    assert _claim().status == "retired"
    assert LDLJ not in {c.id for c in load_claims()}
    check_ratio_rule(load_claims(), load_profiles())  # raises when broken


@pytest.fixture
def ldlj_active(tmp_path: Path, monkeypatch) -> None:
    """A claims directory where the LDLJ claim is active (profiles copied as they are)."""
    target = tmp_path / "claims"
    shutil.copytree(claims_dir(), target)
    path = target / f"{LDLJ}.json"
    document = json.loads(path.read_text())
    path.write_text(json.dumps(document | {"status": "active"}))
    monkeypatch.setenv("CALIBRA_CLAIMS_DIR", str(target))


def test_rubric_penalizes_ldlj_per_policy(ldlj_active):
    values = clean_values(10) | {"ldlj": [-15.0] * 6 + [-17.0, -18.0, -19.0, -20.0]}
    report = make_report(values)
    claims = load_claims()
    assert LDLJ in {c.id for c in claims}
    points = {}
    for policy in POLICY_ORDER:
        _, deductions = score_rubric(report, claims, policy=policy)
        (ldlj,) = [d for d in deductions if d.claim_id == LDLJ]
        points[policy] = ldlj.points
        assert ldlj.n_past == {"act": 4, "bc-mlp": 3, "vla": 2, "diffusion": 1}[policy]
    weights = {p: _claim().policy_penalties["per_policy"][p]["weight"] for p in POLICY_ORDER}
    assert points == pytest.approx({p: weights[p] * {"act": 4, "bc-mlp": 3, "vla": 2,
                                    "diffusion": 1}[p] / 10 for p in POLICY_ORDER})  # fmt: skip
    assert list(points.values()) == sorted(points.values(), reverse=True)
    _, scripted = score_rubric(report, claims, policy="act", dataset_class="scripted")
    assert next(d for d in scripted if d.claim_id == LDLJ).points == pytest.approx(
        0.25 * points["act"]
    )


def test_stage1_ldlj_criterion_is_opt_in_and_policy_conditioned():
    report = make_report(clean_values(5) | {"ldlj": [-15.0, -17.0, -18.0, -20.0, float("nan")]})
    assert quality_filter(report) == {}
    assert sorted(quality_filter(report, ldlj_policy="act")) == [1, 2, 3]
    assert sorted(quality_filter(report, ldlj_policy="diffusion")) == [3]
    assert ldlj_rejections(report, "act")[1] == "ldlj: -17.00 < -16.9 (smoothness.ldlj, act)"


def test_unknown_policy_for_the_criterion_is_an_option_error():
    from calibra_engine.errors import OptionError

    report = make_report(clean_values(2) | {"ldlj": [-15.0, -16.0]})
    with pytest.raises(OptionError, match="policy must be one of"):
        quality_filter(report, ldlj_policy="transformer")


@pytest.mark.real_data
def test_evidence_no_clean_reference_episode_is_flagged_even_for_act():
    """The claim's rule on every profiled reference dataset with a measurable LDLJ."""
    from calibra_engine.audit import audit_batch
    from calibra_engine.formats import load_dataset

    claim = _claim()
    lowest = {}
    for profile in load_profiles():
        if profile.dataset_class not in ("real", "sim"):
            continue
        path = shared_dataset(profile.source["path"])
        values = np.asarray(
            audit_batch(load_dataset(path), dataset_metrics=False).per_episode["ldlj"]
        )
        if not np.isfinite(values).any():  # franka smoke tests: 4-step recordings
            continue
        lowest[profile.name] = float(np.nanmin(values))
        for threshold in (claim.threshold, policy_threshold(claim, "act")):
            flagged = np.count_nonzero(values < threshold) / values.size
            assert flagged <= claim.falsification["value"], (profile.name, threshold)
    assert len(lowest) == 10
    assert min(lowest.values()) == pytest.approx(-15.46, abs=0.05)  # the anchor


def test_prune_ldlj_policy_rejects_only_episodes_past_that_policy_threshold():
    import dataclasses

    from calibra_engine.audit import audit_batch
    from calibra_engine.coreset.api import select_coreset
    from calibra_engine.formats import load_dataset

    batch = load_dataset(Path(__file__).resolve().parents[2] / "assets" / "demo")
    report = audit_batch(batch, dataset_metrics=False)
    clean = [p for p, e in enumerate(report.episodes) if e.verdict == "PASS"][:3]
    ldlj = report.per_episode["ldlj"].copy()
    ldlj[clean] = [-17.0, -18.0, -20.0]  # past ACT's -16.9; only -20 is past Diffusion's -19.7
    jerky = dataclasses.replace(report, per_episode={**report.per_episode, "ldlj": ldlj})

    def rejected(policy):
        coreset = select_coreset(batch, jerky, keep=1.0, ldlj_policy=policy)
        return {p for p, why in coreset.selection.filtered.items() if "smoothness.ldlj" in why}

    assert rejected(None) == set()
    assert rejected("act") == set(clean)
    assert rejected("diffusion") == {clean[2]}


def test_prune_cli_takes_the_ldlj_policy(tmp_path, capsys):
    from calibra_engine.cli import main

    demo = str(Path(__file__).resolve().parents[2] / "assets" / "demo")
    with pytest.raises(SystemExit) as caught:
        main(["prune", demo, "--ldlj-policy", "transformer"])
    assert caught.value.code == 2
    capsys.readouterr()
    assert main(["prune", demo, "--keep", "0.5", "--ldlj-policy", "act", "--json"]) == 0
    with_policy = json.loads(capsys.readouterr().out)
    assert main(["prune", demo, "--keep", "0.5", "--json"]) == 0
    # no demo episode is rougher than ACT's threshold (min LDLJ -15.6): the same coreset
    assert with_policy["selected"] == json.loads(capsys.readouterr().out)["selected"]
