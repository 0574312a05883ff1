"""Episode features: action statistics, validity, standardization, embeddings, PCA."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.coreset.features import (
    _action_statistics,
    episode_features,
    load_embeddings,
)
from calibra_engine.errors import OptionError


def make_batch(episodes: list[np.ndarray]) -> EpisodeBatch:
    lengths = [len(e) for e in episodes]
    action = np.concatenate(episodes).astype(np.float32)
    if action.ndim == 1:
        action = action[:, None]
    time = np.concatenate([np.arange(n) / 10.0 for n in lengths])
    return EpisodeBatch(
        action=action,
        state=None,
        timestamp_s=time,
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(episodes)),
        fps_hz=10.0,
    )


def wavy_batch(n_episodes: int = 8, seed: int = 0) -> EpisodeBatch:
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        n = int(rng.integers(30, 60))
        t = np.linspace(0, 1, n)[:, None]
        episodes.append(np.sin(2 * np.pi * t * rng.uniform(0.5, 2, 3) + rng.uniform(0, 6, 3)))
    return make_batch(episodes)


def test_action_statistics_golden_values():
    # episode 0: [0, 2] -> mean 1, population std 1, two distinct bins -> 1 bit
    # episode 1: [1, 1, 1, 1] -> mean 1, std 0, a single bin -> 0 bits
    batch = make_batch([np.array([0.0, 2.0]), np.array([1.0, 1.0, 1.0, 1.0])])
    stats, names = _action_statistics(batch)
    assert names == ["mean:action_0", "std:action_0", "entropy:action_0"]
    np.testing.assert_allclose(stats, [[1.0, 1.0, 1.0], [1.0, 0.0, 0.0]], atol=1e-12)


def test_non_finite_episode_is_invalid_and_never_leaks_into_other_rows():
    batch = wavy_batch()
    clean = episode_features(batch, pca_components=None)
    action = batch.action.copy()
    action[batch.offsets[2] + 5, 1] = np.nan  # one NaN step in episode 2 only
    dirty = episode_features(
        make_batch([action[batch.episode_rows(i)] for i in range(batch.n_episodes)]),
        pca_components=None,
    )
    assert dirty.valid.tolist() == [True, True, False, True, True, True, True, True]
    assert np.isnan(dirty.matrix[2]).all()
    assert np.isfinite(dirty.matrix[dirty.valid]).all()
    assert clean.valid.all()
    assert np.isnan(dirty.pca_2d[2]).all() and np.isfinite(dirty.pca_2d[dirty.valid]).all()


def test_permuting_episodes_permutes_feature_rows():
    batch = wavy_batch()
    order = np.array([3, 0, 7, 1, 6, 2, 5, 4])
    permuted = make_batch([batch.action[batch.episode_rows(i)] for i in order])
    a = episode_features(batch, pca_components=None).matrix
    b = episode_features(permuted, pca_components=None).matrix
    np.testing.assert_allclose(b, a[order], atol=1e-9)


def test_blocks_get_their_variance_share():
    # stats and fingerprint blocks each carry total variance 1 over valid rows (no report:
    # no quality block), so the whole matrix has total variance 2
    features = episode_features(wavy_batch(), pca_components=None)
    total = ((features.matrix - features.matrix.mean(axis=0)) ** 2).sum(axis=1).mean()
    assert total == pytest.approx(2.0, rel=1e-9)
    assert features.explained_variance.shape == (3,)


def test_pca_keeps_at_most_n_valid_components_and_orders_variance():
    features = episode_features(wavy_batch(n_episodes=5), pca_components=16)
    # 5 centred rows span at most 4 directions, plus a null one from the thin SVD
    assert features.matrix.shape == (5, 5)
    assert features.names[0] == "pc1"
    assert np.all(np.diff(features.explained_variance) <= 1e-12)
    assert features.explained_variance.sum() == pytest.approx(1.0)


def test_collinear_embeddings_explain_all_variance_in_one_component():
    t = np.arange(6, dtype=np.float64)
    embeddings = np.stack([t, 2 * t + 1, -t], axis=1)
    features = episode_features(wavy_batch(n_episodes=6), embeddings=embeddings, pca_components=2)
    np.testing.assert_allclose(features.explained_variance, [1.0, 0.0], atol=1e-12)


def test_embeddings_are_zscored_per_column_without_pca():
    embeddings = np.stack([np.arange(4.0) * 2 + 5, np.array([1.0, 1.0, 1.0, 1.0])], axis=1)
    features = episode_features(
        wavy_batch(n_episodes=4), embeddings=embeddings, pca_components=None
    )
    np.testing.assert_allclose(features.matrix.mean(axis=0), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(features.matrix.std(axis=0), [1.0, 0.0], atol=1e-12)
    assert features.names == ("embedding:0", "embedding:1")


def test_embeddings_with_nan_row_reject_that_episode():
    embeddings = np.ones((4, 2)) * np.arange(4)[:, None]
    embeddings[1, 0] = np.nan
    features = episode_features(wavy_batch(n_episodes=4), embeddings=embeddings)
    assert features.valid.tolist() == [True, False, True, True]


def test_embeddings_of_wrong_shape_are_a_clear_error():
    with pytest.raises(OptionError, match=r"shape \(4, D\).*found shape \(3, 2\)"):
        episode_features(wavy_batch(n_episodes=4), embeddings=np.zeros((3, 2)))


def test_load_embeddings_checks_suffix_pickle_and_rows(tmp_path):
    good = tmp_path / "e.npy"
    np.save(good, np.arange(8.0).reshape(4, 2))
    np.testing.assert_array_equal(load_embeddings(good, n_episodes=4)[:, 1], [1, 3, 5, 7])
    with pytest.raises(OptionError, match=r"shape \(5, D\).*in e\.npy"):
        load_embeddings(good, n_episodes=5)
    text = tmp_path / "e.csv"
    text.write_text("1,2\n")
    with pytest.raises(OptionError, match=r"\.npy file.*'e\.csv'"):
        load_embeddings(text, n_episodes=1)
    pickled = tmp_path / "p.npy"
    np.save(pickled, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(OptionError, match="pickle"):
        load_embeddings(pickled, n_episodes=1)


def test_pca_components_must_be_positive():
    with pytest.raises(OptionError, match="pca_components"):
        episode_features(wavy_batch(), pca_components=0)
