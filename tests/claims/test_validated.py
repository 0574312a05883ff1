"""Validation stamps: a claim file is schema-checked once per exact content, never skipped when it changed."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

from calibra_engine.claims import load_claims, validated
from calibra_engine.claims.registry import _load_claims_cached, claims_dir
from calibra_engine.errors import ClaimError


@pytest.fixture
def claims_copy(tmp_path, monkeypatch):
    """A private copy of the shipped claims and an empty stamp cache."""
    monkeypatch.setenv("CALIBRA_CACHE_DIR", str(tmp_path / "cache"))
    _load_claims_cached.cache_clear()
    directory = tmp_path / "claims"
    shutil.copytree(claims_dir(), directory)
    yield directory
    _load_claims_cached.cache_clear()


def _stamps(tmp_path):
    folder = tmp_path / "cache" / "claims-validated"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def test_first_load_validates_and_stamps_each_claim(claims_copy, tmp_path):
    claims = load_claims(claims_copy, include_retired=True)
    assert len(_stamps(tmp_path)) == len(claims.claims) > 0


def test_stamped_claims_load_without_jsonschema(claims_copy, tmp_path, monkeypatch):
    load_claims(claims_copy)
    _load_claims_cached.cache_clear()
    monkeypatch.setitem(sys.modules, "jsonschema", None)  # importing it now raises ImportError
    assert load_claims(claims_copy).claims


def test_an_edited_claim_is_validated_again(claims_copy, tmp_path):
    load_claims(claims_copy)
    _load_claims_cached.cache_clear()
    path = sorted(claims_copy.glob("*.*.json"))[0]
    document = json.loads(path.read_text())
    document["status"] = "not-a-status"
    path.write_text(json.dumps(document))
    with pytest.raises(ClaimError, match=f"{path.name}: field 'status'"):
        load_claims(claims_copy)


def test_a_changed_schema_voids_every_stamp():
    schema, document = b'{"type": "object"}', b'{"id": "x"}'
    assert validated.stamp_name(schema, document) != validated.stamp_name(schema + b" ", document)
    # the length prefix keeps the boundary between schema and document
    assert validated.stamp_name(b"ab", b"c") != validated.stamp_name(b"a", b"bc")


def test_stamps_off_and_unwritable_cache_still_validate(claims_copy, tmp_path, monkeypatch):
    monkeypatch.setenv("CALIBRA_CACHE_DIR", "")
    assert load_claims(claims_copy).claims
    assert _stamps(tmp_path) == []
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("CALIBRA_CACHE_DIR", str(blocker))  # a file where a directory must be
    _load_claims_cached.cache_clear()
    assert load_claims(claims_copy).claims
    assert not validated.is_stamped(b"{}", b"{}")
