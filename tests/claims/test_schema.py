"""The claim registry validates against claims/schema.json; malformed files name file and field."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from calibra_engine.claims import claims_dir, load_claims
from calibra_engine.errors import ClaimError

POLICIES = ("act", "diffusion", "bc-mlp", "vla")


def test_registry_validates_and_every_claim_has_penalties_for_every_policy():
    # if a committed claim breaks the schema, load_claims raises ClaimError naming the
    # file and field, and this CI test fails with that message
    claims = load_claims()
    assert len(claims) == 11
    for claim in claims:
        assert set(claim.policy_penalties["per_policy"]) == set(POLICIES), claim.id
        assert claim.falsification["statistic"] in {
            "flagged_episode_rate",
            "dataset_mean",
            "ci95_high",
            "ci95_low",
        }


def test_claim_files_carry_no_typed_evidence_or_confidence():
    for path in sorted(claims_dir().glob("*.*.json")):
        document = json.loads(path.read_text())
        assert "evidence" not in document, path.name
        assert "confidence" not in document, path.name


@pytest.fixture
def claims_copy(tmp_path: Path) -> Path:
    target = tmp_path / "claims"
    shutil.copytree(claims_dir(), target, ignore=shutil.ignore_patterns("profiles"))
    return target


def _edit(path: Path, change) -> None:
    document = json.loads(path.read_text())
    change(document)
    path.write_text(json.dumps(document))


def test_wrong_type_names_file_and_field(claims_copy: Path):
    path = claims_copy / "temporal.jitter_cv.json"
    _edit(path, lambda d: d.update(threshold="high"))
    with pytest.raises(ClaimError, match=r"temporal\.jitter_cv\.json: field 'threshold'"):
        load_claims(claims_copy)


def test_bad_nested_penalty_names_the_nested_field(claims_copy: Path):
    path = claims_copy / "faults.zeroed_rate.json"
    _edit(path, lambda d: d["policy_penalties"]["per_policy"]["act"].update(weight=-3))
    with pytest.raises(
        ClaimError,
        match=r"faults\.zeroed_rate\.json: field 'policy_penalties/per_policy/act/weight'",
    ):
        load_claims(claims_copy)


def test_unknown_applies_if_key_is_rejected(claims_copy: Path):
    path = claims_copy / "task.truncated.json"
    _edit(path, lambda d: d["falsification"]["applies_if"].update(robot="franka"))
    with pytest.raises(
        ClaimError, match=r"task\.truncated\.json: field 'falsification/applies_if'"
    ):
        load_claims(claims_copy)


def test_invalid_json_names_file_and_line(claims_copy: Path):
    path = claims_copy / "task.short_episode.json"
    path.write_text('{\n  "id": "task.short_episode",\n  "threshold": ,\n}')
    with pytest.raises(ClaimError, match=r"task\.short_episode\.json: invalid JSON at line 3"):
        load_claims(claims_copy)


def test_missing_required_field_is_named(claims_copy: Path):
    path = claims_copy / "faults.frozen_rate.json"
    _edit(path, lambda d: d.pop("falsification"))
    with pytest.raises(ClaimError, match=r"faults\.frozen_rate\.json: .*'falsification'"):
        load_claims(claims_copy)
