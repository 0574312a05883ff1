"""End to end: the embedded demo through the CLI to a JSON report, against the checked-in one.

Regenerate the expected report on purpose only:
``calibra audit assets/demo --out tests/expected/demo_report.json`` (then review the diff).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from calibra_engine.cli import main

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "assets" / "demo"
FAULTS = json.loads((REPO / "assets" / "demo_faults.json").read_text())


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("audit") / "report.json"
    assert main(["audit", str(DEMO), "--out", str(out)]) == 0
    return json.loads(out.read_text())


def _rounded(value: object) -> object:
    """Floats to 9 significant digits: BLAS and KD-tree summation order moves the last bits."""
    if isinstance(value, float):
        return float(f"{value:.9g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def test_report_matches_the_checked_in_golden_report(demo_report):
    expected = json.loads((REPO / "tests" / "expected" / "demo_report.json").read_text())
    for report in (demo_report, expected):
        report["dataset"].pop("path")
    assert _rounded(demo_report) == _rounded(expected)


def test_every_documented_fault_is_found(demo_report):
    episodes = {e["episode_index"]: e for e in demo_report["episodes"]}
    for index, fault in FAULTS["faults"].items():
        kinds = {f["kind"] for f in episodes[int(index)]["flags"]}
        assert fault["expected_flag"] in kinds, (index, fault, kinds)


def test_no_clean_demo_episode_is_flagged(demo_report):
    faulty = {int(i) for i in FAULTS["faults"]}
    flagged = {e["episode_index"] for e in demo_report["episodes"] if e["verdict"] != "PASS"}
    assert flagged == faulty


def test_flags_carry_frames_claims_and_thresholds(demo_report):
    episodes = {e["episode_index"]: e for e in demo_report["episodes"]}
    frozen = next(f for f in episodes[25]["flags"] if f["kind"] == "frozen_block")
    start, stop = FAULTS["faults"]["25"]["steps"]
    assert frozen["claim"] == "faults.frozen_rate"
    assert frozen["threshold"] == 0.1
    # the detected block covers the injected one (the first frozen step repeats the one before)
    ((found_start, found_stop),) = frozen["frames"]
    assert found_start <= start + 1 and found_stop >= stop
    assert frozen["value"] == pytest.approx((stop - start) / episodes[25]["length"], abs=0.02)


def test_report_schema_fields(demo_report):
    assert demo_report["schema_version"] == "1.0"
    d = demo_report["dataset"]
    assert (d["format"], d["version"], d["episodes"], d["steps"], d["fps_hz"]) == (
        "lerobot",
        "v3.0",
        60,
        FAULTS["n_steps"],
        30.0,
    )
    spike = demo_report["metrics"]["jerk_spike_rate"]
    assert spike["axis"] == "smoothness" and spike["unit"] == "rate"
    low, high = spike["ci95"]
    assert low <= spike["value"] <= high
