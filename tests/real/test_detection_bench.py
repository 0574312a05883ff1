"""The detection bench's targets on the shared real datasets (a smaller, seeded subset).

``benchmarks/bench_detection.py`` runs the full grid; these tests pin the issue #11 targets on
cells small enough for CI: clean-verdict change <= 2 points under transforms a clean dataset
must survive, per-kind recall >= 95% of injected faults, <= 1% untouched-verdict change, and
watch (prefix reference) agreement >= 95%. A cell that misses a target today is listed in
``KNOWN_MISSES`` with its measured number and xfails with that reason only while it misses;
the assertion itself always runs against the target.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench_detection as bench
from calibra_engine.faultinject import FAULT_KINDS
from tests.conftest import shared_dataset

pytestmark = pytest.mark.real_data

DATASETS = ("g1_inspire", "piper_pickplace", "so101_bimanual_cloth", "so101_record_test")
CLEAN_TRANSFORMS = (
    "quantize_0.1",
    "quantize_1",
    "rad<->deg",
    "static_arm",
    "half_fps",
    "shuffle",
    "float64_ulp",
    "subset_30%",
)
# cells that miss a target today, with the measured value (see docs/detection.md)
KNOWN_MISSES: dict[tuple[str, str, str], str] = {
    # measured 3363ce6 (main 8b9e68a + ref 8e60224 + watchdet): in this test's seeded rounds
    # 1 of 2 injected jerk spikes found at half the frame rate (bench: jerk_spikes and
    # small_jerk_spikes 0.67 each, 3 per kind)
    ("so101_bimanual_cloth", "half_fps", "recall"): "jerk_spikes recall 1/2 at half fps "
    "(docs/detection.md)",
}


def _maybe_xfail(dataset: str, transform: str, measure: str) -> None:
    reason = KNOWN_MISSES.get((dataset, transform, measure))
    if reason:
        pytest.xfail(reason)  # a documented miss (docs/detection.md)


_CACHE: dict = {}


def _loaded(name: str):
    if name not in _CACHE:
        shared_dataset(bench.DATASETS[name][0])  # skip (or fail under CI) when absent
        batch = bench.load(name)
        units = bench.DATASETS[name][1]
        base, _ = bench._verdicts(bench._identity(batch, None, units).batch)
        _CACHE[name] = (batch, units, base)
    return _CACHE[name]


@pytest.mark.parametrize("transform", CLEAN_TRANSFORMS)
@pytest.mark.parametrize("dataset", DATASETS)
def test_clean_verdicts_survive_the_transform(dataset, transform):
    batch, units, base = _loaded(dataset)
    if not bench.applies(transform, units):
        pytest.skip(f"{transform} does not apply to {units} data")
    row = bench.run_cell(batch, base, transform, units, subset_rounds=5, faults=False, watch=False)
    if row["clean_change_pp"] > bench.TARGETS["clean_change_pp"]:
        _maybe_xfail(dataset, transform, "clean")  # only while it misses
    assert row["clean_change_pp"] <= bench.TARGETS["clean_change_pp"], row


@pytest.mark.parametrize("transform", ("identity", "quantize_0.1", "static_arm", "half_fps"))
@pytest.mark.parametrize("dataset", DATASETS[:3])
def test_injected_faults_are_found_and_leave_the_others_alone(dataset, transform):
    batch, units, _ = _loaded(dataset)
    moved = bench.TRANSFORMS[transform](batch, np.random.default_rng(0), units).batch
    verdicts, _ = bench._verdicts(moved)
    tally = bench.fault_rounds(moved, verdicts, per_kind=2, seed=1)
    recall = {k: tally.hits[k] / tally.totals[k] for k in FAULT_KINDS if tally.totals[k]}
    missed = {k: r for k, r in recall.items() if r < bench.TARGETS["recall"]}
    changed = 100.0 * tally.changed / tally.untouched
    if missed:
        _maybe_xfail(dataset, transform, "recall")
    assert not missed, (missed, tally.misses)
    if changed > bench.TARGETS["untouched_change_pct"]:
        _maybe_xfail(dataset, transform, "untouched")
    assert changed <= bench.TARGETS["untouched_change_pct"], (tally.changed, tally.untouched)


@pytest.mark.parametrize("transform", ("identity", "shuffle"))
def test_faults_in_a_four_episode_dataset(transform):
    """The bench's so101_record_test cells (one fault is 25% of the dataset).

    Under ``shuffle`` the bench's seed copies an episode onto an *earlier* position, so the
    duplicate group keeps the copy (a tie between identical members) and a frozen block
    starts before the episode first moves (a longer idle start): both count as detected
    only by the bench's group and idle rules (``bench.detected``); before them recall was
    0.33 (exact) and 0.67 (near, frozen). The untouched change was 2.2% (identity) and 1.1%
    (shuffle) before the length fence's one-step IQR floor (a copy over one of the lengths
    373/374/372/373 left an IQR of 0.25 step and the untouched 372-step episode "short").
    """
    dataset = "so101_record_test"
    batch, units, base = _loaded(dataset)
    row = bench.run_cell(batch, base, transform, units, per_kind=3, watch=False)
    missed = {k: r for k, r in row["recall"].items() if r < bench.TARGETS["recall"]}
    assert not missed, (missed, row["misses"])
    assert row["untouched_change_pct"] <= bench.TARGETS["untouched_change_pct"], row


@pytest.mark.parametrize("dataset", DATASETS[:3])
def test_watch_agrees_with_the_full_audit(dataset):
    batch, _, base = _loaded(dataset)
    agree = bench.watch_agreement(batch, base)
    if agree < bench.TARGETS["watch"]:
        _maybe_xfail(dataset, "identity", "watch")
    assert agree >= bench.TARGETS["watch"], agree


# held-out probes (bench_detection --probes) whose clean verdicts are pinned, with the clean
# change measured before the rule each one exposed:
# - as_deltas: positions as declared per-step deltas (the old Δ²-as-jerk rule: 1.8-82 points);
# - angle_wrap: every non-gripper dim an angle crossing its cut (unwrapping: 75-100 points);
# - rotation_vector: three joint dims as a down-facing gripper's canonical rotation vector
#   (rotations read on one name: 15-98 points);
# - second_task: a tenth of the episodes another task (per-task references: 7.0-9.1 points);
#   datasets under 50 episodes keep the pooled reference by design, so only G1 and Piper.
ANGLE_DATASETS = ("g1_inspire", "piper_pickplace", "so101_record_test")
PINNED_PROBES = [
    *(("as_deltas", name) for name in DATASETS),
    *(("angle_wrap", name) for name in ANGLE_DATASETS),
    *(("rotation_vector", name) for name in ANGLE_DATASETS),
    *(("second_task", name) for name in ("g1_inspire", "piper_pickplace")),
]


@pytest.mark.parametrize(("probe", "name"), PINNED_PROBES)
def test_held_out_probes_keep_the_clean_verdicts(probe, name):
    batch, units, base = _loaded(name)
    row = bench.run_cell(batch, base, probe, units, faults=False, watch=False)
    assert row["clean_change_pp"] <= bench.TARGETS["clean_change_pp"]  # measured: 0.0
