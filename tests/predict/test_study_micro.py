"""The predictor study's pipeline (benchmarks/experiments/predictor_study.py) on its micro
configuration: train, resume, score, analyse; plus the statistics on hand-made inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch", reason="torch not installed: pip install -e '.[experiments]'")

from benchmarks.experiments.predictor_study import CONFIGS, score, train
from benchmarks.experiments.study_stats import markdown_table, spearman_ci


def test_spearman_ci_on_hand_made_pairs():
    perfect = spearman_ci(np.arange(10.0), np.arange(10.0) ** 2)
    assert perfect["rho"] == pytest.approx(1.0) and perfect["n"] == 10
    assert perfect["ci95"] == pytest.approx([1.0, 1.0])
    reversed_ = spearman_ci(np.arange(8.0), -np.arange(8.0))
    assert reversed_["rho"] == pytest.approx(-1.0) and reversed_["p_value"] < 1e-6
    constant = spearman_ci(np.full(6, 100.0), np.arange(6.0))
    assert np.isnan(constant["rho"]) and np.isnan(constant["p_value"])
    noisy = spearman_ci(np.array([1, 2, 3, 4, 5, 6.0]), np.array([2, 1, 4, 3, 6, 5.0]))
    lo, hi = noisy["ci95"]
    assert lo <= noisy["rho"] <= hi and noisy["rho"] == pytest.approx(0.8286, abs=1e-3)


@pytest.mark.slow  # trains three tiny policies
def test_micro_study_trains_resumes_and_scores(tmp_path):
    config = CONFIGS["micro"]
    first = train(config, tmp_path)
    assert len(first["records"]) == len(config.datasets)  # one policy, one seed
    assert {r["outcome"] for r in first["records"]} == {"success_rate"}
    again = train(config, tmp_path)  # everything recorded: nothing retrained
    assert again["records"] == first["records"]
    document = score(config, tmp_path, None)
    saved = json.loads((tmp_path / "predictor_study_micro.json").read_text())
    assert saved["summary"] == json.loads(json.dumps(document["summary"]))
    (row,) = [r for r in document["summary"] if r["subset"] == "all"]
    assert row["policy"] == "bc-mlp" and row["n"] == len(config.datasets)
    assert "after_loo" in row  # 11 datasets: each left out, 10 to refit on
    for name, scores in document["scores"].items():
        assert 0.0 <= scores["bc-mlp"]["heuristic_score"] <= 100.0, name
    assert "| bc-mlp | all | 11 |" in markdown_table(document["summary"])
