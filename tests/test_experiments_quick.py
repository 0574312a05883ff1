"""The coreset experiments (benchmarks/experiments) on a micro configuration: determinism and schema."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import shared_dataset

pytest.importorskip("torch", reason="torch not installed: pip install -e '.[torch]'")

from benchmarks.experiments import report, stats
from benchmarks.experiments.run import CONFIGS, run_config

RECORD_FIELDS = {
    "experiment", "dataset", "variant", "seed", "method", "keep", "policy", "schedule",
    "n_selected_episodes", "n_selected_steps", "n_gradient_steps", "compute_saved",
}  # fmt: skip


@pytest.fixture(scope="module")
def micro_runs() -> tuple[dict, dict]:
    shared_dataset("so101_bimanual_cloth/dataset")
    config = CONFIGS["micro"]
    return run_config(config, jobs=1), run_config(config, jobs=1)


@pytest.mark.real_data
def test_micro_is_deterministic(micro_runs: tuple[dict, dict]) -> None:
    first, second = micro_runs
    assert first["records"] == second["records"]
    assert len(first["records"]) == 12  # cloth: 2 seeds x 2 methods x 2 schedules; synthetic: 2 x 2


@pytest.mark.real_data
def test_micro_records_have_documented_fields(micro_runs: tuple[dict, dict]) -> None:
    results, _ = micro_runs
    assert {
        "schema_version",
        "config",
        "created_utc",
        "machine",
        "torch_version",
        "records",
    } <= set(results)
    for record in results["records"]:
        assert set(record) >= RECORD_FIELDS
        metric = "success_rate" if record["experiment"] == "synthetic" else "heldout_mse"
        assert np.isfinite(record[metric])
        if record["schedule"] == "fixed_steps":
            assert record["n_gradient_steps"] == 40 and record["compute_saved"] == 0.0
        else:  # same epochs as Full: 40 steps scaled by the selected share of the pool's steps
            expected = max(1, round(40 * record["n_selected_steps"] / record["n_pool_steps"]))
            assert record["n_gradient_steps"] == expected


@pytest.mark.real_data
def test_micro_selection_sizes_and_filter(micro_runs: tuple[dict, dict]) -> None:
    results, _ = micro_runs
    for record in results["records"]:
        if record["experiment"] == "table1":
            # 25 episodes, 5 held out (20 %), pool 20; 30 % of 20 = 6
            assert record["n_pool_episodes"] == 20 and record["n_selected_episodes"] == 6
        elif record["method"] == "calibra":
            # synthetic seed 0: the stage-1 filter rejects all 20 corrupted and 20 duplicates
            assert record["n_selected_episodes"] == 30
            assert record["n_corrupted_selected"] == record["n_duplicate_selected"] == 0
    summary = report.summarize(results)
    assert {r["dataset"] for r in summary["table1"]} == {"so101_bimanual_cloth", "pooled"}


def test_stats_golden_values() -> None:
    # [1, 2, 3]: mean 2, sem 1/sqrt(3); t(0.975, 2) = 4.3027 -> half width 2.4841
    ci = stats.mean_ci(np.array([1.0, 2.0, 3.0]))
    assert ci["mean"] == 2.0
    assert ci["ci95_t"] == pytest.approx([2.0 - 2.4841, 2.0 + 2.4841], abs=1e-4)
    assert stats.improvement_pct(np.array([0.5]), np.array([2.0]))[0] == 75.0
