"""The fingerprint index's principal directions: the Gram-matrix shortcut spans the same subspace."""

import numpy as np
import pytest

from calibra_engine.watch.neighbors import FingerprintIndex, _top_directions


def _scatter_directions(sample, k):
    _, vectors = np.linalg.eigh(sample.T @ sample)
    return vectors[:, ::-1][:, :k]


@pytest.mark.parametrize(("n_rows", "n_features"), [(5, 40), (30, 120), (60, 40)])
def test_same_subspace_as_the_scatter_eigendecomposition(n_rows, n_features):
    rng = np.random.default_rng(n_rows)
    # distinct variances so the top 8 directions are well defined
    sample = rng.normal(size=(n_rows, n_features)) * np.geomspace(10, 0.1, n_features)
    sample -= sample.mean(axis=0)
    expected = _scatter_directions(sample, 8)[:, : min(8, n_rows - 1)]
    found = _top_directions(sample, 8)
    assert found.shape == (n_features, min(8, n_rows - 1) if n_rows < n_features else 8)
    np.testing.assert_allclose(found.T @ found, np.eye(found.shape[1]), atol=1e-10)
    np.testing.assert_allclose(found @ found.T, expected @ expected.T, atol=1e-8)


def test_identical_rows_give_a_basis_and_an_exact_nearest():
    assert _top_directions(np.zeros((3, 10)), 8).shape == (10, 8)
    index = FingerprintIndex(near_radius=0.03)
    index.rebuild(np.ones((4, 20)), np.arange(4, dtype=np.uint64))
    assert index.nearest(np.ones(20)).distance == 0.0
