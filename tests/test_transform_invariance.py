"""Transforms a dataset's verdicts must not depend on, on the embedded demo (its faults included).

The transforms are the detection bench's held-out probes (``benchmarks/bench_detection.py``,
``PROBE_TRANSFORMS``); the bench runs them on the shared real datasets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.bench_detection import PROBE_TRANSFORMS, _identity
from calibra_engine.audit import audit_batch
from calibra_engine.formats.detect import load_dataset

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"


@pytest.fixture(scope="module")
def demo_and_verdicts():
    batch = load_dataset(DEMO)
    return batch, audit_batch(_identity(batch, None, "").batch, dataset_metrics=False)


def _kinds(report):
    return [(e.verdict, sorted({f.kind for f in e.flags})) for e in report.episodes]


@pytest.mark.parametrize("transform", ["negate", "no_state", "float16"])
def test_sign_state_and_half_precision_change_no_verdict_or_flag(demo_and_verdicts, transform):
    batch, base = demo_and_verdicts
    moved = PROBE_TRANSFORMS[transform](batch, np.random.default_rng(0), "")
    assert _kinds(audit_batch(moved.batch, dataset_metrics=False)) == _kinds(base)


def test_per_dimension_units_and_offsets_change_only_what_zero_means(demo_and_verdicts):
    batch, base = demo_and_verdicts
    moved = PROBE_TRANSFORMS["per_dim_units"](batch, np.random.default_rng(0), "")
    report = audit_batch(moved.batch, dataset_metrics=False)
    assert report.verdicts.tolist() == base.verdicts.tolist()
    changed = [
        (e.episode_index, sorted({f.kind for f in b.flags} ^ {f.kind for f in e.flags}))
        for e, b in zip(report.episodes, base.episodes, strict=True)
        if {f.kind for f in e.flags} != {f.kind for f in b.flags}
    ]
    # an offset turns a block of zeros into a block of another constant: zeroed -> frozen
    assert all(kinds == ["frozen_block", "zeroed_block"] for _, kinds in changed)


def test_double_frame_rate_keeps_every_clean_episode_clean(demo_and_verdicts):
    batch, base = demo_and_verdicts
    moved = PROBE_TRANSFORMS["double_fps"](batch, np.random.default_rng(0), "")
    assert moved.batch.n_steps == 2 * batch.n_steps - batch.n_episodes
    report = audit_batch(moved.batch, dataset_metrics=False)
    clean = base.verdicts == "PASS"
    assert (report.verdicts[clean] == "PASS").all()
    assert (report.verdicts[~clean] != "PASS").all()  # every fault still found
