"""Temporal metrics: golden clocks, invariants, and a per-episode reference loop."""

from __future__ import annotations

import glob

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given

from calibra_engine.batch import EpisodeBatch, concat_batches, offsets_from_lengths
from calibra_engine.errors import OptionError
from calibra_engine.metrics.temporal import temporal_metrics
from tests.conftest import shared_dataset
from tests.metrics.production import TEMPORAL
from tests.strategies import batch_from_episodes, batch_scales, episode_batches

DT_S = 1.0 / 30.0


def _clock(timestamps, *, fps_hz=30.0):
    return batch_from_episodes(
        [np.zeros(len(t)) for t in timestamps], timestamps_s=timestamps, fps_hz=fps_hz
    )


def test_perfect_clock_has_zero_jitter_and_no_dropout():
    metrics = temporal_metrics(_clock([np.arange(100) * DT_S]), **TEMPORAL)
    # Δt constant up to float64 rounding of k/30 (~1e-17 s) → CV ~1e-15.
    assert metrics.jitter_cv[0] == pytest.approx(0.0, abs=1e-12)
    assert metrics.dropout_rate[0] == 0.0
    assert metrics.n_missing_steps[0] == 0
    assert metrics.gaps.start_step.size == 0


def test_one_dropped_step_at_30_hz_is_one_gap_of_two_intervals():
    t = np.delete(np.arange(31) * DT_S, 10)  # step 10 never recorded
    metrics = temporal_metrics(_clock([t]), **TEMPORAL)
    assert metrics.n_gaps.tolist() == [1]
    assert metrics.gap_duration_s == pytest.approx([2 / 30], abs=1e-12)
    assert metrics.n_missing_steps.tolist() == [1]
    # the gap sits between stored steps 9 and 10: range [9, 11)
    assert (metrics.gaps.start_step[0], metrics.gaps.stop_step[0]) == (9, 11)
    assert metrics.dropout_rate[0] == pytest.approx(1 / 29)  # 30 steps → 29 intervals
    assert metrics.jitter_cv[0] == pytest.approx(0.0, abs=1e-12)  # gaps excluded from jitter


def test_alternating_intervals_give_cv_equal_to_e():
    # Δt = d(1+e), d(1−e), ... (even count): mean d, population std d·e → CV = e.
    e = 0.3
    intervals = DT_S * (1 + e * np.tile([1.0, -1.0], 50))
    metrics = temporal_metrics(_clock([np.concatenate([[0.0], np.cumsum(intervals)])]), **TEMPORAL)
    assert metrics.jitter_cv[0] == pytest.approx(e, rel=1e-9)


def test_gaussian_jitter_of_30_percent_is_detected():
    rng = np.random.default_rng(0)
    intervals = DT_S * (1 + 0.3 * rng.standard_normal(3000))
    metrics = temporal_metrics(_clock([np.concatenate([[0.0], np.cumsum(intervals)])]), **TEMPORAL)
    # 3000 samples: the sample CV has std ≈ 0.3/sqrt(2·3000) ≈ 0.004; clipping at 2× drops
    # the |z| > 3.3 tail (0.1%) which lowers the std by < 1%.
    assert metrics.jitter_cv[0] == pytest.approx(0.3, abs=0.015)


def test_backwards_and_duplicate_timestamps_are_counted_separately():
    t = np.array([0.0, 1.0, 2.0, 2.0, 1.5, 3.0, 4.0]) * DT_S
    metrics = temporal_metrics(_clock([t]), **TEMPORAL)
    assert metrics.duplicate_count.tolist() == [1]
    assert metrics.non_monotonic_count.tolist() == [1]
    assert (metrics.duplicates.start_step[0], metrics.duplicates.stop_step[0]) == (2, 4)
    assert (metrics.non_monotonic.start_step[0], metrics.non_monotonic.stop_step[0]) == (3, 5)
    # 2.0 → 1.5 → 3.0: the 1.5-interval jump (=1.5×nominal) is not a gap at factor 2
    assert metrics.n_gaps.tolist() == [0]


def test_synthesized_clock_and_one_step_episode():
    batch = batch_from_episodes([np.zeros(5), np.zeros(1)], fps_hz=30.0)
    metrics = temporal_metrics(batch, **TEMPORAL)
    assert metrics.jitter_cv[0] == 0.0
    assert np.isnan(metrics.jitter_cv[1])
    assert np.isnan(metrics.dropout_rate[1])


def test_non_finite_timestamps_are_missing_not_errors():
    t = np.arange(10) * DT_S
    t[4] = np.nan
    metrics = temporal_metrics(_clock([t]), **TEMPORAL)
    assert metrics.n_gaps.tolist() == [0]
    assert metrics.dropout_rate[0] == 0.0  # 7 finite intervals, none gapped


def test_dropout_factor_must_exceed_one():
    with pytest.raises(OptionError, match=r"dropout_factor must be > 1; found 0\.5"):
        temporal_metrics(_clock([np.arange(3) * DT_S]), dropout_factor=0.5)


def _reference(batch: EpisodeBatch, nominal_s: float, factor: float = 2.0) -> dict:
    out = {"jitter_cv": [], "dropout_rate": [], "n_missing_steps": [], "gap_rows": []}
    for e in range(batch.n_episodes):
        t = batch.timestamp_s[batch.episode_rows(e)]
        dt = np.diff(t)
        gaps = dt >= 0.99 * factor * nominal_s
        regular = dt[(dt > 0) & ~gaps]
        out["jitter_cv"].append(regular.std() / regular.mean() if regular.size else np.nan)
        out["dropout_rate"].append(gaps.mean() if dt.size else np.nan)
        out["n_missing_steps"].append(int(sum(round(d / nominal_s) - 1 for d in dt[gaps])))
        out["gap_rows"] += [(e, i) for i in np.flatnonzero(gaps)]
    return out


@given(episode_batches(max_length=40, jitter_rate=0.6))
def test_matches_reference_loop(batch):
    metrics = temporal_metrics(batch, **TEMPORAL)
    ref = _reference(batch, metrics.nominal_dt_s)
    np.testing.assert_allclose(metrics.jitter_cv, ref["jitter_cv"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(metrics.dropout_rate, ref["dropout_rate"])
    np.testing.assert_array_equal(metrics.n_missing_steps, ref["n_missing_steps"])
    got = list(
        zip(metrics.gaps.episode_position.tolist(), metrics.gaps.start_step.tolist(), strict=True)
    )
    assert got == ref["gap_rows"]


@given(
    episode_batches(min_episodes=2, max_length=30, n_dims=2, jitter_rate=0.5),
    episode_batches(n_dims=2, jitter_rate=0.1),
)
def test_permutation_and_concatenation(a, b):
    scales = batch_scales(concat_batches([a, b]))
    both = temporal_metrics(concat_batches([a, b]), scales=scales, **TEMPORAL)
    parts = [temporal_metrics(x, scales=scales, **TEMPORAL) for x in (a, b)]
    for name in ("jitter_cv", "dropout_rate", "n_missing_steps", "n_gaps"):
        expected = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(getattr(both, name), expected)
    order = np.random.default_rng(a.n_episodes).permutation(a.n_episodes)
    permuted = temporal_metrics(a.select(order), scales=scales, **TEMPORAL)
    whole = temporal_metrics(a, scales=scales, **TEMPORAL)
    np.testing.assert_array_equal(permuted.jitter_cv, whole.jitter_cv[order])
    np.testing.assert_array_equal(permuted.dropout_rate, whole.dropout_rate[order])


@pytest.mark.real_data
def test_real_lerobot_float32_clock_is_clean():
    root = shared_dataset("g1_inspire_lerobot")
    files = sorted(glob.glob(str(root / "data" / "chunk-000" / "episode_*.parquet")))[:20]
    stamps = [pq.read_table(f, columns=["timestamp"]).column(0).to_numpy() for f in files]
    lengths = [len(s) for s in stamps]
    batch = EpisodeBatch(
        action=np.zeros((sum(lengths), 1), np.float32),
        state=None,
        timestamp_s=np.concatenate(stamps).astype(np.float64),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(len(files)),
        fps_hz=30.0,
    )
    metrics = temporal_metrics(batch, **TEMPORAL)
    # float32 k/30 quantization: ~1e-5 CV measured; 0.01 is the "clean" ceiling.
    assert np.all(metrics.jitter_cv < 0.01)
    assert metrics.n_gaps.sum() == 0
