"""calibra claims / calibra profile through the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from calibra_engine.claims import claims_dir, load_claims, load_profiles
from calibra_engine.claims.evidence import claim_evidence
from calibra_engine.cli import main
from tests.conftest import REPO_ROOT


@pytest.fixture
def registry_copy(tmp_path: Path, monkeypatch) -> Path:
    target = tmp_path / "claims"
    shutil.copytree(claims_dir(), target)
    monkeypatch.setenv("CALIBRA_CLAIMS_DIR", str(target))
    return target


def test_claims_json_matches_recomputed_evidence(capsys):
    assert main(["claims", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    evidence = claim_evidence(load_claims(), load_profiles())
    assert document["n_claims"] == len(evidence)
    for row in document["claims"]:
        expected = evidence[row["id"]].confidence
        assert (row["n_supports"], row["n_contradicts"]) == (
            expected.n_supports,
            expected.n_contradicts,
        )
        assert row["confidence"] == expected.name


def test_contradiction_is_loud(registry_copy: Path, capsys):
    path = registry_copy / "profiles" / "g1_inspire_lerobot.json"
    profile = json.loads(path.read_text())
    profile["claim_statistics"]["temporal.jitter_cv"]["flagged_episode_rate"] = 0.5
    path.write_text(json.dumps(profile))
    assert main(["claims"]) == 0
    out = capsys.readouterr().out
    assert "!! CONTRADICTED by g1_inspire_lerobot: flagged_episode_rate = 0.5 <= 0.1 FAILS" in out
    assert "claim(s) contradicted by reference data" in out


def test_ratio_rule_broken_exits_2(registry_copy: Path, capsys):
    for path in sorted((registry_copy / "profiles").glob("*.json"))[:2]:
        path.unlink()
    assert main(["claims"]) == 2
    assert "ratio rule broken: 11 active claims but only 9" in capsys.readouterr().err


def test_profile_writes_the_documented_fields(tmp_path: Path, capsys):
    demo = str(REPO_ROOT / "assets" / "demo")
    args = ["profile", demo, "--name", "demo", "--class", "scripted", "--out-dir", str(tmp_path)]
    assert main(args) == 0
    assert "task.truncated" in capsys.readouterr().out
    (profile,) = load_profiles(tmp_path)
    assert (profile.name, profile.dataset_class, profile.control) == (
        "demo",
        "scripted",
        "position",
    )
    assert profile.dataset["n_episodes"] == 60
    assert profile.data_fingerprint.startswith("sha256:")
    assert set(profile.claim_statistics) == {c.id for c in load_claims()}
    assert len(profile.metrics["jitter_cv"]["ci95"]) == 2
    assert main(["profile", demo, "--name", "Bad Name", "--out-dir", str(tmp_path)]) == 2
