"""Flags carry their WARN and FAIL limits; the threshold and the printed limit are the one that fired."""

from __future__ import annotations

from pathlib import Path

import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.claims import load_claims
from calibra_engine.formats.detect import load_dataset

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
CLAIMS = load_claims()


@pytest.fixture(scope="module")
def flags():
    report = audit_batch(load_dataset(DEMO), claims=CLAIMS, n_resamples=10)
    return [f for e in report.episodes for f in e.flags]


def test_jerk_flags_print_the_limit_that_fired(flags):
    claim = CLAIMS.by_id("smoothness.jerk_spike_rate")
    jerk = [f for f in flags if f.kind == "jerk_spikes"]
    assert {f.severity for f in jerk} == {"WARN", "FAIL"}  # the demo has both
    for flag in jerk:
        assert (flag.warn_threshold, flag.fail_threshold) == (claim.threshold, claim.fail_threshold)
        fired = claim.fail_threshold if flag.severity == "FAIL" else claim.threshold
        assert flag.threshold == fired
        assert flag.message.endswith(f"(limit {fired:.1%})")
        assert (flag.severity == "FAIL") == (flag.value > claim.fail_threshold)
        document = flag.to_dict()
        assert document["threshold"] == fired
        assert document["warn_threshold"] == claim.threshold
        assert document["fail_threshold"] == claim.fail_threshold


def test_a_fail_claim_has_no_warn_limit_and_a_check_neither(flags):
    frozen = next(f for f in flags if f.kind == "frozen_block")
    claim = CLAIMS.by_id(frozen.claim)
    assert claim.severity == "FAIL"
    assert (frozen.warn_threshold, frozen.fail_threshold) == (None, claim.threshold)
    assert frozen.threshold == claim.threshold
    exact = next(f for f in flags if f.kind == "exact_duplicate")
    assert (exact.warn_threshold, exact.fail_threshold) == (None, None)
    assert exact.to_dict()["warn_threshold"] is None
