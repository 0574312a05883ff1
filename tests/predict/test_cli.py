"""predict / outcomes / calibrate / certify end to end through the CLI (demo dataset)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from calibra_engine.claims import load_claims
from calibra_engine.cli import main
from calibra_engine.predict.api import predict_dataset
from calibra_engine.predict.store import Outcome, OutcomeStore
from tests.conftest import REPO_ROOT, shared_dataset

DEMO = str(REPO_ROOT / "assets" / "demo")


@pytest.fixture
def home(tmp_path: Path, monkeypatch) -> Path:
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


def _json(capsys) -> object:
    return json.loads(capsys.readouterr().out)


def test_cli_and_api_agree(home, capsys):
    # the reference implementation printed 100% on the CLI and 85.3% from the API for the
    # same data; here both run predict_policies, so the numbers are identical
    assert main(["predict", DEMO, "--policy", "act", "--json"]) == 0
    cli = _json(capsys)
    api = predict_dataset(DEMO, policy="act").to_dict()
    assert cli["score"] == api["score"]
    assert cli["deductions"] == api["deductions"]
    assert cli["score"] < 100.0  # the demo has documented faults
    assert all(d["claim"] and d["confidence"] for d in cli["deductions"])


def test_record_blend_and_outcome_listing(home, capsys):
    assert main(["predict", DEMO, "--policy", "act", "--record-outcome", "0.3"]) == 0
    capsys.readouterr()
    assert main(["predict", DEMO, "--policy", "act", "--json"]) == 0
    blended = _json(capsys)
    # one exact match (distance 0): empirical weight 0.15, empirical score 30
    assert blended["blend"]["empirical_weight"] == pytest.approx(0.15)
    expected = 0.85 * blended["heuristic_score"] + 0.15 * 30.0
    assert blended["score"] == pytest.approx(expected)
    assert blended["blend"]["matches"][0]["success"] == 0.3
    assert main(["outcomes", "list", "--json"]) == 0
    (row,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert (row["policy"], row["success"], row["dataset_path"]) == ("act", 0.3, DEMO)


def test_record_outcome_out_of_range_is_rejected_before_loading(home, capsys):
    assert main(["predict", "/does/not/exist", "--record-outcome", "82"]) == 2
    assert "in [0, 1]" in capsys.readouterr().err
    assert not home.exists()


def test_unwritable_home_reports_and_writes_nothing(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    monkeypatch.setenv("CALIBRA_HOME", str(blocker / "home"))
    assert main(["predict", DEMO, "--policy", "act", "--record-outcome", "0.5"]) == 2
    assert "set CALIBRA_HOME to a writable directory" in capsys.readouterr().err


def test_corrupt_store_exit_2_with_salvage_hint(home, capsys, tmp_path):
    home.mkdir()
    (home / "outcomes.sqlite").write_bytes(b"garbage" * 500)
    assert main(["outcomes", "list"]) == 2
    assert "--salvage" in capsys.readouterr().err
    assert main(["outcomes", "export", str(tmp_path / "r.jsonl"), "--salvage"]) == 0
    assert "salvaged 0 outcome(s)" in capsys.readouterr().out


def test_import_export_via_cli(home, capsys, tmp_path):
    path = tmp_path / "in.jsonl"
    path.write_text('{"success": 0.5, "fingerprint": {"a": 0}}\nnope\n')
    assert main(["outcomes", "import", str(path)]) == 0
    captured = capsys.readouterr()
    assert "imported 1 outcome(s)" in captured.out
    assert "skipped 1 bad line(s)" in captured.out
    assert "line 2: invalid JSON" in captured.err
    assert main(["outcomes", "export", str(tmp_path / "out.jsonl")]) == 0
    assert len((tmp_path / "out.jsonl").read_text().splitlines()) == 1


def test_calibrate_needs_ten_then_fits_and_predict_uses_latest(home, capsys):
    assert main(["calibrate"]) == 2
    assert "at least 10 recorded outcomes" in capsys.readouterr().err
    store = OutcomeStore()
    features = [{"faults.zeroed_rate": x / 10, "task.truncated": 0.0} for x in range(1, 11)]
    store.record_many(
        [
            Outcome(
                success=1 - 0.6 * f["faults.zeroed_rate"], fingerprint={}, features=f, policy="act"
            )
            for f in features
        ]
    )
    assert main(["calibrate", "--policy", "act"]) == 0
    out = capsys.readouterr().out
    assert "act: weights v1 from 10 outcomes" in out
    assert "leave-one-out" in out
    assert main(["predict", DEMO, "--policy", "act", "--json"]) == 0
    latest = _json(capsys)
    assert latest["weights"] == "v1"
    zeroed = [d for d in latest["deductions"] if d["claim"] == "faults.zeroed_rate"]
    assert zeroed[0]["weight"] == pytest.approx(60.0)  # fitted: success = 1 - 0.6 x
    assert main(["predict", DEMO, "--policy", "act", "--weights", "default", "--json"]) == 0
    assert _json(capsys)["weights"] == "default"


def test_certify_exit_codes(home, capsys):
    assert main(["certify", DEMO]) == 0  # every claim's flagged rate stays <= 10%
    assert "PASS: 11/11 claims met" in capsys.readouterr().out
    assert main(["certify", DEMO, "--policy", "act", "--min-score", "99.5"]) == 1
    assert "predicted score (act)" in capsys.readouterr().out
    assert main(["certify", DEMO, "--min-score", "50"]) == 2  # needs --policy
    assert main(["certify", "/does/not/exist"]) == 2


@pytest.mark.real_data
def test_certify_names_the_failed_claims_on_real_data(home, capsys):
    # so101_record_test's idle starts contradict task.idle_rate; which claims fail follows the
    # detectors (robosuite lift failed one until delta commands stopped counting as jerk, #11)
    recorded = shared_dataset("so101_record_test")
    assert main(["certify", str(recorded), "--class", "real", "--json"]) == 1
    failed = json.loads(capsys.readouterr().out)["failed_claims"]
    assert failed
    assert main(["certify", str(recorded), "--class", "real"]) == 1
    out = capsys.readouterr().out
    for claim_id in failed:
        assert f"FAILED {claim_id} [" in out
    assert f"FAIL: {len(load_claims()) - len(failed)}/{len(load_claims())} claims met" in out
