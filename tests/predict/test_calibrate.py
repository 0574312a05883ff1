"""NNLS calibration: recovers known weights, leave-one-out error, versioned weights."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.claims import load_claims
from calibra_engine.errors import OptionError
from calibra_engine.predict.api import resolve_weights
from calibra_engine.predict.calibrate import NotEnoughOutcomesError, calibrate_store, fit_weights
from calibra_engine.predict.store import Outcome, OutcomeStore

DEFAULT = {"c.a": 10.0, "c.b": 10.0, "c.unseen": 7.0}
TRUE = {"c.a": 40.0, "c.b": 5.0}


def _outcomes(n: int, *, policy: str = "act", seed: int = 0) -> list[Outcome]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, size=(n, 2))
    success = 1 - (x @ np.array([TRUE["c.a"], TRUE["c.b"]])) / 100  # exact linear model
    return [
        Outcome(
            success=float(s),
            fingerprint={"c.a": float(a), "c.b": float(b)},
            features={"c.a": float(a), "c.b": float(b), "c.unseen": 0.0},
            policy=policy,
        )
        for (a, b), s in zip(x, success, strict=True)
    ]


def test_recovers_known_weights_and_loo_error_drops():
    calibration = fit_weights(_outcomes(12), DEFAULT, policy="act")
    assert calibration.weights["c.a"] == pytest.approx(40.0, abs=1e-8)
    assert calibration.weights["c.b"] == pytest.approx(5.0, abs=1e-8)
    assert calibration.weights["c.unseen"] == 7.0  # no signal: keeps its default
    assert calibration.fitted == ("c.a", "c.b")
    assert calibration.loo_mae_after == pytest.approx(0.0, abs=1e-6)
    assert calibration.loo_mae_before > 5.0  # default 10/10 misses the true 40/5


def test_weights_are_non_negative():
    outcomes = _outcomes(12)
    # make c.b *raise* success: least squares would give it a negative weight
    flipped = [
        Outcome(
            success=min(1.0, o.success + 0.3 * o.features["c.b"]),
            fingerprint=o.fingerprint,
            features=o.features,
            policy="act",
        )
        for o in outcomes
    ]
    assert fit_weights(flipped, DEFAULT, policy="act").weights["c.b"] == 0.0


def test_needs_ten_outcomes():
    with pytest.raises(NotEnoughOutcomesError, match=r"at least 10 .* the store has 9"):
        fit_weights(_outcomes(9), DEFAULT, policy="act")


def test_calibrate_store_versions_and_resolve(tmp_path):
    store = OutcomeStore(tmp_path / "o.sqlite")
    claims = load_claims()
    assert resolve_weights(store, "act", "latest") == (None, "default")
    store.record_many(
        [
            Outcome(success=0.5, fingerprint={}, features={"faults.zeroed_rate": x}, policy="act")
            for x in np.linspace(0.1, 1.0, 10)
        ]
    )
    _, first = calibrate_store(store, claims, policy="act")
    _, second = calibrate_store(store, claims, policy="act")
    assert (first.version, second.version) == (1, 2)
    weights, label = resolve_weights(store, "act", "latest")
    assert label == "v2"
    assert weights == second.weights
    assert resolve_weights(store, "act", "1")[1] == "v1"
    assert resolve_weights(store, "act", "default") == (None, "default")
    with pytest.raises(OptionError, match="calibrated for 'act', not 'vla'"):
        resolve_weights(store, "vla", 1)
    with pytest.raises(OptionError, match="no calibrated weights version 7"):
        resolve_weights(store, "act", 7)
    with pytest.raises(NotEnoughOutcomesError, match="policy 'vla'"):
        calibrate_store(store, claims, policy="vla")
