"""Detection quality on a real dataset: recall of injected faults, stability, no length bias."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.faultinject import FAULT_KINDS
from calibra_engine.formats.detect import load_dataset
from calibra_engine.formats.lerobot.write import write_lerobot_v3
from tests.conftest import shared_dataset
from tests.fault_injector import EXPECTED_FLAG, inject_faults, plan_injections, resample_episodes

pytestmark = pytest.mark.real_data

N_ROUNDS = 5
PER_KIND = 2  # 10 injected episodes per kind over the rounds


@pytest.fixture(scope="module")
def g1():
    return load_dataset(shared_dataset("g1_inspire_lerobot"))


@pytest.fixture(scope="module")
def g1_baseline(g1):
    return audit_batch(g1, n_resamples=50)


def _flag_kinds(report) -> list[set[str]]:
    return [{f.kind for f in e.flags} for e in report.episodes]


def test_most_real_episodes_pass_the_baseline_audit(g1_baseline):
    counts = g1_baseline.verdict_counts()
    # enough clean episodes to inject into, and a clean dataset is not flagged wholesale
    assert counts["PASS"] >= 70, counts


@pytest.fixture(scope="module")
def injection_rounds(g1, g1_baseline):
    passing = np.flatnonzero(g1_baseline.verdicts == "PASS")
    rounds = []
    for seed in range(N_ROUNDS):
        rng = np.random.default_rng(seed)
        plan, twins = plan_injections(passing[passing >= 5], per_kind=PER_KIND, rng=rng)
        injected = inject_faults(g1, plan, twins, seed=seed)
        rounds.append((injected, audit_batch(injected.batch, n_resamples=50)))
    return rounds


def test_every_fault_kind_is_recalled_in_95_percent_of_injected_episodes(injection_rounds):
    hits = dict.fromkeys(FAULT_KINDS, 0)
    totals = dict.fromkeys(FAULT_KINDS, 0)
    for injected, report in injection_rounds:
        kinds = _flag_kinds(report)
        for position, fault in injected.plan.items():
            totals[fault] += 1
            hits[fault] += bool(set(EXPECTED_FLAG[fault]) & kinds[position])
    recall = {k: hits[k] / totals[k] for k in FAULT_KINDS}
    missed = {k: r for k, r in recall.items() if r < 0.95}
    assert not missed, f"recall below 95%: {missed} (all: {recall})"


def test_untouched_episodes_keep_their_verdict(g1_baseline, injection_rounds):
    before = g1_baseline.verdicts
    changed = total = 0
    for injected, report in injection_rounds:
        touched = set(injected.plan)
        untouched = np.array([p for p in range(len(before)) if p not in touched])
        changed += int((report.verdicts[untouched] != before[untouched]).sum())
        total += untouched.size
    assert changed / total <= 0.02, f"{changed} of {total} untouched episodes changed verdict"


def test_injected_copy_on_disk_round_trips_through_the_adapter(g1, tmp_path, injection_rounds):
    injected, report = injection_rounds[0]
    root = write_lerobot_v3(injected.batch, tmp_path / "injected")
    reloaded = audit_batch(load_dataset(root), n_resamples=50)
    assert [e.verdict for e in reloaded.episodes] == [e.verdict for e in report.episodes]


@pytest.mark.parametrize("n_resamples", [50])
def test_clean_episodes_are_flagged_at_the_same_rate_at_any_length(g1, g1_baseline, n_resamples):
    passing = np.flatnonzero(g1_baseline.verdicts == "PASS")
    rates = {}
    for n_steps in (50, 100, 200):
        resampled = resample_episodes(g1, passing, n_steps)
        report = audit_batch(resampled, n_resamples=n_resamples)
        rates[n_steps] = float(np.mean(report.verdicts != "PASS"))
    spread = max(rates.values()) - min(rates.values())
    assert spread <= 0.02, rates


@pytest.mark.parametrize("name", ["piper_act_pickplace/dataset", "so101_bimanual_cloth/dataset"])
def test_truncations_that_end_mid_motion_are_flagged_truncated(name):
    batch = load_dataset(shared_dataset(name))
    plan = {p: "truncation" for p in range(5, batch.n_episodes, 10)}
    report = audit_batch(inject_faults(batch, plan, {}, seed=0).batch, n_resamples=20)
    kinds = _flag_kinds(report)
    assert all("truncated" in kinds[p] for p in plan), [sorted(kinds[p]) for p in plan]
