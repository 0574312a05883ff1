"""kNN blend: inverse-distance weights, empirical weight growing with matches, 60% cap."""

from __future__ import annotations

import math

import pytest

from calibra_engine.errors import OptionError
from calibra_engine.predict.blend import blend_outcomes
from calibra_engine.predict.store import Outcome


def _outcome(success: float, a: float, b: float = 0.0, id_: int = 1) -> Outcome:
    return Outcome(success=success, fingerprint={"a": a, "b": b}, features={}, id=id_)


def test_no_outcomes_keeps_the_heuristic():
    blend = blend_outcomes(80.0, {"a": 0.0, "b": 0.0}, [])
    assert (blend.score, blend.empirical_weight, blend.matches) == (80.0, 0.0, ())


def test_one_exact_match():
    # distance 0 -> closeness exp(0) = 1 -> alpha = 0.15; empirical = 100 x 0.4
    blend = blend_outcomes(80.0, {"a": 0.1, "b": 0.0}, [_outcome(0.4, 0.1)])
    assert blend.empirical_weight == pytest.approx(0.15)
    assert blend.empirical_score == pytest.approx(40.0)
    assert blend.score == pytest.approx(0.85 * 80 + 0.15 * 40)
    assert blend.matches[0].distance == 0.0


def test_empirical_weight_is_capped_at_60_percent():
    four = [_outcome(0.5, 0.2, id_=i) for i in range(4)]
    assert blend_outcomes(90.0, {"a": 0.2, "b": 0.0}, four).empirical_weight == pytest.approx(0.6)
    ten = [_outcome(0.5, 0.2, id_=i) for i in range(10)]
    blend = blend_outcomes(90.0, {"a": 0.2, "b": 0.0}, ten, k=10)
    assert blend.empirical_weight == 0.6
    assert blend.score == pytest.approx(0.4 * 90 + 0.6 * 50)


def test_inverse_distance_weights_and_normalized_distance():
    # feature a: values 0.0 and 0.2 -> std 0.1 (> floor 0.05); b constant -> floor 0.05
    near, far = _outcome(1.0, 0.0, id_=1), _outcome(0.0, 0.2, id_=2)
    blend = blend_outcomes(50.0, {"a": 0.0, "b": 0.0}, [near, far], k=2)
    d_far = math.sqrt(((0.2 / 0.1) ** 2 + 0.0) / 2)  # RMS over 2 features = sqrt(2)
    assert [m.outcome_id for m in blend.matches] == [1, 2]
    assert blend.matches[1].distance == pytest.approx(d_far)
    w_near, w_far = 1 / 0.05, 1 / (d_far + 0.05)
    assert blend.empirical_score == pytest.approx(100 * w_near / (w_near + w_far))
    assert blend.empirical_weight == pytest.approx(0.15 * (1 + math.exp(-d_far)))


def test_k_limits_matches_and_incompatible_fingerprints_are_ignored():
    outcomes = [_outcome(0.5, i / 10, id_=i) for i in range(6)]
    outcomes.append(Outcome(success=1.0, fingerprint={"other": 0.0}, features={}, id=99))
    blend = blend_outcomes(50.0, {"a": 0.0, "b": 0.0}, outcomes, k=3)
    assert [m.outcome_id for m in blend.matches] == [0, 1, 2]
    with pytest.raises(OptionError, match="k must be at least 1"):
        blend_outcomes(50.0, {"a": 0.0}, outcomes, k=0)
