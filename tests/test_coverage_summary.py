"""Dataset-level coverage summaries: intervals contain their estimates; moments match PCA."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.audit.coverage_summary import (
    _first_component_share,
    _moments,
    coverage_summaries,
    first_component_summary,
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


def test_projected_moments_match_the_plain_moments_when_nothing_is_cut():
    """A full orthonormal basis as directions gives the same share and interval."""
    rng = np.random.default_rng(4)
    episodes = [np.cumsum(rng.normal(size=(40, 5)), 0).astype(np.float32) for _ in range(25)]
    batch = batch_from_episodes(episodes)
    scales = dataset_scales(batch)
    plain, plain_layout = _moments(batch, scales)
    basis = np.linalg.qr(rng.normal(size=(5, 5)))[0]
    projected, layout = _moments(batch, scales, basis)
    assert layout.n_columns == 1 + 5 + 25 + 1 + 5
    share = _first_component_share(plain.sum(axis=0, keepdims=True), plain_layout)
    rotated = _first_component_share(projected.sum(axis=0, keepdims=True), layout)
    assert rotated[0] == pytest.approx(share[0], rel=1e-9)
    a = first_component_summary(plain, n_resamples=300, rng=2, layout=plain_layout)
    b = first_component_summary(projected, n_resamples=300, rng=2, layout=layout)
    np.testing.assert_allclose([b.value, *b.ci95], [a.value, *a.ci95], rtol=1e-9)


def test_wide_actions_use_a_table_linear_in_the_dimensions():
    rng = np.random.default_rng(5)
    latent = [np.cumsum(rng.normal(size=(60, 3)), 0) for _ in range(4)]
    mixing = rng.normal(size=(3, 2000))
    batch = batch_from_episodes([(z @ mixing).astype(np.float32) for z in latent])
    scales = dataset_scales(batch)
    summary = coverage_summaries(batch, scales=scales, n_resamples=200)["pca_explained_variance_1"]
    direct = pca_explained_variance(batch, n_components=1, scales=scales)[0]
    assert summary.value == pytest.approx(direct, rel=1e-9)
    low, high = summary.ci95
    assert low <= summary.value + 1e-9 and summary.value - 1e-9 <= high
