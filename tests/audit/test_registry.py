"""The metric registry is complete, agrees with the claims and the audit, and the docs table is current."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.audit.registry import (
    BENIGN_KINDS,
    DATASET_METRICS,
    FLAG_KIND,
    METRICS,
    POISON_KINDS,
    registry_table,
    spec,
)
from calibra_engine.claims import Check, load_claims
from calibra_engine.formats.detect import load_dataset

REPO = Path(__file__).resolve().parents[2]
CLAIMS = load_claims()


@pytest.fixture(scope="module")
def demo_report():
    return audit_batch(load_dataset(REPO / "assets" / "demo"), claims=CLAIMS, n_resamples=10)


def test_the_docs_table_is_generated_from_the_registry():
    assert registry_table() in (REPO / "docs" / "metric-registry.md").read_text()


def test_every_claim_and_check_thresholds_a_registered_flagged_metric():
    for item in (*CLAIMS.claims, *CLAIMS.checks):
        metric = spec(item.metric)
        assert metric.flag_kind, item.id
        assert metric.claim == item.id, (item.id, metric.claim)
        if not isinstance(item, Check):
            assert set(metric.parameters) <= set(item.parameters), item.id


def test_every_spec_names_an_existing_claim_and_kernel():
    ids = {c.id for c in (*CLAIMS.claims, *CLAIMS.checks)}
    for metric in METRICS:
        assert metric.claim is None or metric.claim in ids, metric.name
        assert bool(metric.claim) == bool(metric.flag_kind), metric.name
        module, _, attribute = f"calibra_engine.{metric.kernel}".rpartition(".")
        try:
            owner = importlib.import_module(module)
        except ModuleNotFoundError:  # a method: module.Class.method
            module, _, cls = module.rpartition(".")
            owner = getattr(importlib.import_module(module), cls)
        assert hasattr(owner, attribute), metric.kernel


def test_the_audit_measures_exactly_the_registered_metrics(demo_report):
    assert set(demo_report.per_episode) == {m.name for m in METRICS}
    assert set(DATASET_METRICS) <= set(demo_report.metrics)
    for name, (source, unit, axis, _) in DATASET_METRICS.items():
        summary = demo_report.metrics[name]
        assert (summary.unit, summary.axis) == (unit, axis), name
        assert spec(source).summary == name


def test_flag_kinds_split_into_poison_and_benign():
    assert set(FLAG_KIND.values()) == POISON_KINDS | BENIGN_KINDS
    assert not POISON_KINDS & BENIGN_KINDS
    assert len(set(FLAG_KIND.values())) == len(FLAG_KIND)  # one metric per flag kind
