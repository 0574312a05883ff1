"""The full loop (issue #14 item 2): record a prediction, record the outcome next to it,
list predicted vs observed, calibrate with held-out errors, and the ratio-rule gate."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from calibra_engine.claims import claims_dir
from calibra_engine.cli import main
from calibra_engine.predict.predictions import recorded_predictions
from calibra_engine.predict.store import Outcome, OutcomeStore
from tests.conftest import REPO_ROOT

DEMO = str(REPO_ROOT / "assets" / "demo")


@pytest.fixture
def home(tmp_path: Path, monkeypatch) -> Path:
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


def _predict_json(capsys, *extra: str) -> dict:
    assert main(["predict", DEMO, "--policy", "act", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_record_stores_the_prediction_and_the_outcome_keeps_that_score(home, capsys, tmp_path):
    first = _predict_json(capsys, "--record", "--note", "before training")
    (stored,) = recorded_predictions(OutcomeStore())
    assert (stored.policy, stored.score, stored.note) == ("act", first["score"], "before training")
    assert stored.rubric_version == first["rubric_version"]
    assert stored.rubric_version.startswith("rubric 1, weights default, claims ")
    assert stored.fingerprint == first["fingerprint"]
    assert stored.data_fingerprint.startswith("sha256:")
    # an outcome of identical data recorded meanwhile moves today's blended score ...
    other = {"success": 0.0, "policy": "act", "fingerprint": first["fingerprint"], "features": {}}
    (tmp_path / "o.jsonl").write_text(json.dumps(other) + "\n")
    assert main(["outcomes", "import", str(tmp_path / "o.jsonl")]) == 0
    capsys.readouterr()
    now = _predict_json(capsys)
    assert now["score"] < first["score"]
    # ... but the outcome is stored next to what was predicted before training
    assert main(["predict", DEMO, "--policy", "act", "--record-outcome", "0.82"]) == 0
    err = capsys.readouterr().err
    assert f"predicted {first['score']:.1f} by prediction #{stored.id}" in err
    outcome = OutcomeStore().outcomes()[-1]
    assert outcome.predicted_score == first["score"] and outcome.prediction_id == stored.id
    assert outcome.error == pytest.approx(first["score"] - 82.0)
    assert outcome.rubric_version == stored.rubric_version
    assert main(["outcomes", "list"]) == 0
    listed = capsys.readouterr().out
    assert "predicted  observed   error" in listed
    row = next(line.split() for line in listed.splitlines() if line.strip().startswith("#2"))
    assert row[2:6] == ["act", f"{first['score']:.1f}", "82.0", f"{first['score'] - 82:+.1f}"]
    assert "without an outcome" not in listed  # the recorded prediction got its outcome
    assert main(["outcomes", "list", "--json"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert rows[-1]["error"] == pytest.approx(first["score"] - 82.0)
    assert rows[0]["error"] is None  # the imported outcome had no predicted score


def test_outcome_without_a_recorded_prediction_uses_this_runs_score(home, capsys):
    assert main(["predict", DEMO, "--policy", "act", "--record-outcome", "0.5"]) == 0
    err = capsys.readouterr().err
    assert "this run's prediction (no earlier --record" in err
    (outcome,) = OutcomeStore().outcomes()
    assert outcome.prediction_id is None and outcome.predicted_score is not None


def test_list_shows_predictions_waiting_for_an_outcome(home, capsys):
    assert main(["predict", DEMO, "--record"]) == 0  # all four policies
    assert "recorded prediction #4 (vla" in capsys.readouterr().err
    assert main(["outcomes", "list"]) == 0
    out = capsys.readouterr().out
    assert "0 outcome(s)" in out and "4 recorded prediction(s) without an outcome yet" in out


def test_old_store_without_prediction_columns_is_read_and_migrated(home, capsys):
    home.mkdir()
    connection = sqlite3.connect(home / "outcomes.sqlite")
    connection.executescript(
        """CREATE TABLE outcomes (id INTEGER PRIMARY KEY, recorded_at TEXT NOT NULL, policy TEXT,
        success REAL NOT NULL, note TEXT NOT NULL DEFAULT '', dataset_path TEXT NOT NULL
        DEFAULT '', data_fingerprint TEXT NOT NULL DEFAULT '', fingerprint_json TEXT NOT NULL,
        features_json TEXT NOT NULL, calibra_version TEXT NOT NULL DEFAULT '');
        CREATE TABLE weights (version INTEGER PRIMARY KEY, created_at TEXT NOT NULL,
        policy TEXT NOT NULL, n_outcomes INTEGER NOT NULL, weights_json TEXT NOT NULL,
        loo_mae_before REAL, loo_mae_after REAL);
        INSERT INTO outcomes (recorded_at, policy, success, fingerprint_json, features_json)
        VALUES ('2026-01-01T00:00:00+00:00', 'act', 0.4, '{}', '{}');"""
    )
    connection.close()
    (old,) = OutcomeStore().outcomes()
    assert old.success == 0.4 and old.predicted_score is None and old.error is None
    assert main(["outcomes", "list"]) == 0
    assert "  -  " in capsys.readouterr().out
    assert main(["predict", DEMO, "--policy", "act", "--record-outcome", "0.6"]) == 0
    assert [o.success for o in OutcomeStore().outcomes()] == [0.4, 0.6]
    assert OutcomeStore().outcomes()[1].predicted_score is not None


def test_calibrate_reports_both_held_out_errors_and_the_recorded_one(home, capsys):
    features = [{"faults.zeroed_rate": x / 10} for x in range(1, 12)]
    OutcomeStore().record_many(
        [
            Outcome(
                success=1 - 0.6 * f["faults.zeroed_rate"],
                fingerprint={},
                features=f,
                policy="act",
                predicted_score=90.0,
            )
            for f in features
        ]
    )
    assert main(["calibrate", "--policy", "act"]) == 0
    out = capsys.readouterr().out
    assert "held-out mean absolute error (score points): default weights" in out
    assert "refit 0.00 (leave-one-out)" in out  # the data follow the linear model exactly
    expected = sum(abs(90.0 - 100 * (1 - 0.6 * f["faults.zeroed_rate"])) for f in features) / 11
    assert f"predictions recorded before training: mean absolute error {expected:.2f}" in out


@pytest.fixture
def thin_evidence(tmp_path: Path, monkeypatch) -> Path:
    """A claims directory with every claim but only three reference profiles."""
    target = tmp_path / "claims"
    shutil.copytree(claims_dir(), target, ignore=shutil.ignore_patterns("profiles"))
    (target / "profiles").mkdir()
    for profile in sorted((claims_dir() / "profiles").glob("*.json"))[:3]:
        shutil.copy(profile, target / "profiles" / profile.name)
    monkeypatch.setenv("CALIBRA_CLAIMS_DIR", str(target))
    return target


def test_predict_audit_warn_and_certify_fails_while_the_ratio_rule_is_broken(
    home, thin_evidence, capsys
):
    assert main(["predict", DEMO, "--policy", "act"]) == 0
    assert "warning: ratio rule broken" in capsys.readouterr().err
    assert main(["audit", DEMO, "--json"]) == 0
    assert "warning: ratio rule broken" in capsys.readouterr().err
    assert main(["certify", DEMO]) == 1
    captured = capsys.readouterr()
    assert "FAILED ratio rule: ratio rule broken" in captured.out
    assert "only 3 distinct profiled reference datasets" in captured.out


def test_no_ratio_warning_with_the_shipped_claims(home, capsys):
    assert main(["predict", DEMO, "--policy", "act"]) == 0
    assert "ratio rule" not in capsys.readouterr().err
