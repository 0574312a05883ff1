"""compare: B - A per metric with an independent-resampling bootstrap CI."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.reports import DiagnosticReport, EpisodeResult
from calibra_engine.reports.compare import compare_reports
from tests.conftest import REPO_ROOT


def _report(**per_episode: list[float]) -> DiagnosticReport:
    n = len(next(iter(per_episode.values())))
    return DiagnosticReport(
        dataset={"path": "x"},
        metrics={},
        episodes=[EpisodeResult(i, 10, "PASS", ()) for i in range(n)],
        per_episode={k: np.asarray(v, dtype=np.float64) for k, v in per_episode.items()},
    )


def test_constant_shift_is_significant_with_zero_width_ci():
    a = _report(jitter_cv=[0.1] * 8, ldlj=[-5.0] * 8)
    b = _report(jitter_cv=[0.3] * 5, ldlj=[-5.0] * 5)
    rows = {r.metric: r for r in compare_reports(a, b, n_resamples=200)}
    assert rows["jitter_cv"].difference == pytest.approx(0.2)
    assert rows["jitter_cv"].ci95 == pytest.approx((0.2, 0.2))
    assert rows["jitter_cv"].significant
    assert rows["ldlj"].difference == 0.0
    assert not rows["ldlj"].significant


def test_overlapping_samples_are_not_significant_and_nan_is_excluded():
    # same values 0..4 on both sides (mean 2), so the difference is 0 and its CI spans 0
    a = _report(m=[*(np.arange(40) % 5), np.nan])
    b = _report(m=list((np.arange(35) + 2) % 5))
    (row,) = compare_reports(a, b, n_resamples=500)
    assert (row.n_episodes_a, row.n_episodes_b) == (40, 35)
    assert row.difference == pytest.approx(0.0)
    assert row.ci95[0] < 0 < row.ci95[1]
    assert not row.significant


def test_only_shared_metrics_and_seeded():
    a, b = _report(x=[0.0, 1.0, 2.0], y=[1.0] * 3), _report(x=[1.0, 2.0, 3.0])
    first = compare_reports(a, b, n_resamples=100, rng=3)
    assert [r.metric for r in first] == ["x"]
    assert first == compare_reports(a, b, n_resamples=100, rng=3)


def test_cli_dataset_against_itself_has_no_significant_change(capsys):
    demo = str(REPO_ROOT / "assets" / "demo")
    assert main(["compare", demo, demo, "--json", "--n-resamples", "100"]) == 0
    import json

    rows = json.loads(capsys.readouterr().out)["metrics"]
    assert rows
    assert not any(r["significant"] for r in rows)
    assert all(r["difference"] in (0.0, None) for r in rows)
