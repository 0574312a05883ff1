"""Top principal components at cost linear in d: each path against a dense eigendecomposition."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.metrics import principal
from calibra_engine.metrics.principal import top_components


def _dense(values: np.ndarray, scale: np.ndarray, k: int):
    rows = values[np.isfinite(values).all(axis=1)].astype(np.float64) / scale
    covariance = np.cov(rows, rowvar=False)
    eigen, vectors = np.linalg.eigh(covariance)
    return eigen[::-1][:k], vectors[:, ::-1][:, :k], float(np.trace(covariance))


def _low_rank(n_rows: int, n_dims: int, seed: int) -> np.ndarray:
    """Rank-5 signal with decaying variances plus small isotropic noise."""
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.normal(size=(n_dims, 5)))[0]
    signal = rng.normal(size=(n_rows, 5)) * np.array([10.0, 6.0, 4.0, 2.0, 1.0])
    return (signal @ basis.T + 0.01 * rng.normal(size=(n_rows, n_dims))).astype(np.float32)


@pytest.mark.parametrize(
    ("n_rows", "n_dims"),
    [
        (400, 7),  # covariance
        pytest.param(60, 900, marks=pytest.mark.slow),  # Gram
        pytest.param(3000, 700, marks=pytest.mark.slow),  # randomized
    ],
)
def test_each_path_matches_the_dense_eigendecomposition(n_rows, n_dims):
    values = _low_rank(n_rows, n_dims, seed=n_dims)
    values[3, 2] = np.nan  # a non-finite row is skipped
    scale = np.linspace(0.5, 2.0, n_dims)
    found = top_components(values, scale, n_components=3)
    eigen, vectors, trace = _dense(values, scale, 3)
    np.testing.assert_allclose(found.variances, eigen, rtol=1e-6)
    assert found.total_variance == pytest.approx(trace, rel=1e-9)
    assert found.n_rows == n_rows - 1
    alignment = np.abs(np.sum(found.directions * vectors, axis=0))
    np.testing.assert_allclose(alignment, 1.0, atol=1e-6)


def test_no_dense_d_by_d_matrix_past_the_cap(monkeypatch):
    """Past MAX_COVARIANCE_DIMS the covariance path is never taken, whatever n is."""
    called = []
    monkeypatch.setattr(
        principal, "_covariance_components", lambda *a: called.append(a) or pytest.fail()
    )
    values = _low_rank(2 * principal.MAX_COVARIANCE_DIMS, principal.MAX_COVARIANCE_DIMS + 1, 0)
    found = top_components(values, np.ones(values.shape[1]), n_components=2)
    assert not called and found.variances.shape == (2,)


def test_fewer_than_two_finite_rows_give_none():
    assert top_components(np.array([[1.0, np.nan], [2.0, 3.0]]), np.ones(2), n_components=1) is None
