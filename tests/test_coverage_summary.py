"""Dataset-level coverage summaries: intervals contain their estimates; moments match PCA."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.audit.coverage_summary import (
    _first_component_share,
    _moments,
    coverage_summaries,
)
from calibra_engine.metrics.coverage import pca_explained_variance
from calibra_engine.metrics.scales import dataset_scales
from tests.strategies import batch_from_episodes


@pytest.fixture
def batch():
    rng = np.random.default_rng(3)
    episodes = [np.cumsum(rng.normal(size=(int(rng.integers(20, 60)), 4)), 0) for _ in range(30)]
    return batch_from_episodes([e.astype(np.float32) for e in episodes])


def test_pooled_moments_reproduce_the_direct_pca_share(batch):
    scales = dataset_scales(batch)
    table, n_dims = _moments(batch, scales)
    pooled = table.sum(axis=0, keepdims=True)
    direct = pca_explained_variance(batch, n_components=1, scales=scales)[0]
    assert _first_component_share(pooled, n_dims)[0] == pytest.approx(direct, rel=1e-9)


def test_every_interval_contains_its_estimate(batch):
    summaries = coverage_summaries(batch, scales=dataset_scales(batch), n_resamples=200)
    assert set(summaries) == {"action_entropy_bits", "pca_explained_variance_1"}
    for summary in summaries.values():
        low, high = summary.ci95
        assert low <= summary.value <= high, summary
        assert high - low > 0


def test_collinear_actions_have_all_variance_on_the_first_component():
    line = np.linspace(0, 1, 50)[:, None] * np.array([[1.0, 2.0, -1.0]])
    batch = batch_from_episodes([line.astype(np.float32), (line[::-1] * 0.5).astype(np.float32)])
    share = coverage_summaries(batch, scales=dataset_scales(batch), n_resamples=50)
    assert share["pca_explained_variance_1"].value == pytest.approx(1.0, abs=1e-6)
