"""The rubric: policy-conditioned thresholds, weights, class scale; every deduction cites a claim."""

from __future__ import annotations

import pytest

from calibra_engine.claims import load_claims
from calibra_engine.errors import OptionError
from calibra_engine.predict.rubric import penalty_features, score_rubric
from tests.predict.synthetic import clean_values, make_report


def _report_with_velocity_jumps():
    values = clean_values(4)
    # ACT threshold 0.005 (weight 30): episodes 1, 2 past; diffusion 0.02 (weight 12): episode 2
    values["velocity_discontinuity_rate"] = [0.0, 0.006, 0.03, 0.004]
    return make_report(values)


def test_clean_data_scores_100_with_no_deductions():
    score, deductions = score_rubric(make_report(clean_values(5)), load_claims(), policy="act")
    assert (score, deductions) == (100.0, ())


def test_act_is_most_sensitive_to_velocity_discontinuities():
    report, claims = _report_with_velocity_jumps(), load_claims()
    act_score, (act,) = score_rubric(
        report,
        claims,
        policy="act",
        confidences={"smoothness.velocity_discontinuity_rate": "STRONG"},
    )
    assert act.claim_id == "smoothness.velocity_discontinuity_rate"
    assert act.confidence == "STRONG"
    assert (act.n_past, act.threshold, act.weight) == (2, 0.005, 30.0)
    assert act.points == pytest.approx(15.0)  # 30 x 2/4
    assert act_score == pytest.approx(85.0)
    diffusion_score, (diffusion,) = score_rubric(report, claims, policy="diffusion")
    assert diffusion.points == pytest.approx(3.0)  # 12 x 1/4
    assert diffusion.confidence == "NOT VALIDATED"  # no confidences given
    assert diffusion_score == pytest.approx(97.0)


def test_diffusion_tolerates_jerk_below_the_fail_level():
    values = clean_values(4)
    values["jerk_spike_rate"] = [0.01, 0.01, 0.0, 0.0]  # past 0 (ACT), below 0.02 (diffusion)
    report, claims = make_report(values), load_claims()
    assert score_rubric(report, claims, policy="diffusion") == (100.0, ())
    act_score, _ = score_rubric(report, claims, policy="act")
    assert act_score == pytest.approx(92.5)  # 15 x 2/4


def test_scripted_data_is_lightly_penalized_on_smoothness():
    report = _report_with_velocity_jumps()
    score, (deduction,) = score_rubric(
        report, load_claims(), policy="act", dataset_class="scripted"
    )
    assert deduction.class_scale == 0.25
    assert score == pytest.approx(100 - 15.0 * 0.25)
    features = penalty_features(report, load_claims(), policy="act", dataset_class="scripted")
    assert features["smoothness.velocity_discontinuity_rate"] == pytest.approx(0.5 * 0.25)


def test_calibrated_weights_replace_defaults_and_score_is_clipped_at_zero():
    values = clean_values(2)
    values["zeroed_rate"] = [1.0, 1.0]
    values["frozen_rate"] = [1.0, 1.0]
    report = make_report(values)
    score, deductions = score_rubric(report, load_claims(), policy="act")
    assert score == pytest.approx(100 - 30 - 25)
    score, deductions = score_rubric(
        report, load_claims(), policy="act", weights={"faults.zeroed_rate": 90.0}
    )
    assert score == 0.0
    assert [d.claim_id for d in deductions] == ["faults.zeroed_rate", "faults.frozen_rate"]


def test_min_direction_and_nan_values():
    values = clean_values(4)
    # near duplicates are flagged *below* 0.02; NaN (no neighbour) is never past
    values["near_duplicate_distance"] = [0.01, float("nan"), 0.5, 0.019]
    _, (deduction,) = score_rubric(make_report(values), load_claims(), policy="vla")
    assert (deduction.n_past, deduction.direction) == (2, "min")
    assert deduction.points == pytest.approx(5 * 2 / 4)


def test_unknown_policy_or_class():
    report = make_report(clean_values(2))
    with pytest.raises(OptionError, match="policy must be one of act, diffusion"):
        score_rubric(report, load_claims(), policy="gpt")
    with pytest.raises(OptionError, match="dataset class must be one of"):
        score_rubric(report, load_claims(), policy="act", dataset_class="video")
