"""Coreset selection on the shared real datasets: fault contamination, coverage, exact exports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.coreset.export import coreset_document, export_filtered_dataset
from calibra_engine.coreset.plan import FILTERING_STRATEGIES, STRATEGIES, plan_coreset
from calibra_engine.coreset.quality import quality_filter
from calibra_engine.coreset.summary import coreset_summary
from calibra_engine.errors import OptionError
from calibra_engine.formats.detect import load_dataset
from tests.conftest import shared_dataset
from tests.coreset.rerun_lerobot import episode_actions, rerun_actions
from tests.fault_injector import inject_faults, plan_injections

pytestmark = pytest.mark.real_data

HDF5 = "robosuite_v1.0.1/robosuite/models/assets/demonstrations"
DATASETS = (
    "g1_inspire_lerobot",
    "so101_bimanual_cloth/dataset",
    "piper_act_pickplace/dataset",
    "so101_record_test",
    "franka_teach_mcap",
    f"{HDF5}/door/panda/demo.hdf5",
    f"{HDF5}/lift/panda/demo.hdf5",
)
_CACHE: dict[str, tuple] = {}


def audited(name: str):
    if name not in _CACHE:
        batch = load_dataset(shared_dataset(name))
        _CACHE[name] = (batch, audit_batch(batch, dataset_metrics=False))
    return _CACHE[name]


@pytest.fixture(scope="module")
def injected_g1():
    batch, report = audited("g1_inspire_lerobot")
    passing = np.flatnonzero(report.verdicts == "PASS")
    plan, twins = plan_injections(passing[passing >= 5], per_kind=2, rng=np.random.default_rng(0))
    injected = inject_faults(batch, plan, twins, seed=0)
    return injected, audit_batch(injected.batch, dataset_metrics=False)


def _kept(injected, report, strategy: str) -> set[int]:
    return set(
        plan_coreset(injected.batch, report, strategy=strategy).selection(0.3).selected.tolist()
    )


def test_calibra_keeps_no_injected_fault_at_30_percent(injected_g1):
    injected, report = injected_g1
    kept = _kept(injected, report, "calibra")
    assert len(kept) == 30
    assert kept.isdisjoint(injected.plan)  # 20 injected episodes (2 per fault kind), none kept
    for duplicate, original in injected.twins.items():
        assert not {duplicate, original} <= kept


def test_random_shows_the_expected_contamination(injected_g1):
    injected, report = injected_g1
    # 30 of 100 episodes uniformly: expect 30·20/100 = 6 injected episodes (hypergeometric)
    faulty = len(_kept(injected, report, "random") & set(injected.plan))
    assert 3 <= faulty <= 10
    # farthest-point diversity without the filter is worse still: faults are outliers
    assert len(_kept(injected, report, "diversity") & set(injected.plan)) > faulty


@pytest.mark.parametrize("name", DATASETS)
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_works_on_every_shared_dataset(name, strategy):
    batch, report = audited(name)
    n_clean = batch.n_episodes - len(quality_filter(report))
    if strategy in FILTERING_STRATEGIES and n_clean == 0:
        with pytest.raises(OptionError, match="--strategy diversity"):
            plan_coreset(batch, report, strategy=strategy)
        return
    plan = plan_coreset(batch, report, strategy=strategy, keep=0.3)
    selection = plan.selection(0.3)
    document = coreset_document(plan, selection, dataset_path=name, keep=0.3)
    json.dumps(document, allow_nan=False)
    assert len(document["selected"]) + len(document["rejected"]) == batch.n_episodes
    assert len(set(document["selected"])) == selection.selected.size >= 1


# name -> coverage must beat random strictly (datasets with a single episode, or with
# identical features (franka: all-zero actions), can only tie)
COVERAGE = {
    "g1_inspire_lerobot": True,
    "so101_bimanual_cloth/dataset": True,
    "piper_act_pickplace/dataset": True,
    "so101_record_test": True,
    f"{HDF5}/door/panda/demo.hdf5": False,
}


@pytest.mark.parametrize("name", sorted(COVERAGE))
@pytest.mark.parametrize("strategy", ["calibra", "kcenter"])
def test_coverage_beats_random(name, strategy):
    batch, report = audited(name)
    plan = plan_coreset(batch, report, strategy=strategy)
    summary = coreset_summary(plan, plan.selection(0.3))
    if COVERAGE[name]:
        assert summary.coverage_mean_distance < summary.random_coverage_mean_distance
    else:
        assert summary.coverage_mean_distance == summary.random_coverage_mean_distance == 0.0


def test_franka_near_copies_keep_their_best_member_through_the_filter():
    # the four recordings are near copies of each other (one group); the group keeps episode 1,
    # the only one whose other flags are all benign (idle), so stage 1 keeps exactly it
    batch, report = audited("franka_teach_mcap")
    assert report.verdict_counts()["PASS"] == 0
    (group,) = report.duplicate_groups
    assert (group.kept, group.members) == (1, (0, 1, 2, 3))
    assert sorted(quality_filter(report)) == [0, 2, 3]
    plan = plan_coreset(batch, report, strategy="calibra")
    assert plan.order.tolist() == [1]


EXPORTABLE = (
    "g1_inspire_lerobot",
    "so101_bimanual_cloth/dataset",
    "piper_act_pickplace/dataset",
    "so101_record_test",
    f"{HDF5}/door/panda/demo.hdf5",
)


@pytest.mark.parametrize("name", EXPORTABLE)
def test_exports_reload_exactly(name, tmp_path):
    batch, report = audited(name)
    selection = plan_coreset(batch, report, strategy="diversity").selection(0.3)
    out = export_filtered_dataset(shared_dataset(name), batch, selection, tmp_path / "out")
    exported = load_dataset(out)
    expected = batch.select(np.sort(selection.selected))
    np.testing.assert_array_equal(exported.action, expected.action)
    np.testing.assert_array_equal(exported.state, expected.state)
    np.testing.assert_array_equal(exported.timestamp_s, expected.timestamp_s)
    np.testing.assert_array_equal(exported.lengths, expected.lengths)
    if batch.source.format == "lerobot":
        from rerun.experimental import LeRobotReader

        reader = LeRobotReader(out)
        assert reader.episodes() == list(range(exported.n_episodes))
        np.testing.assert_array_equal(rerun_actions(reader, 0), episode_actions(exported, 0))
