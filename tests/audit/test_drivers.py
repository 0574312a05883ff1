"""One audit core, three drivers: in memory, streamed in chunks, and watch, episode by episode.

Watch is run against the reference of the whole dataset (``IncrementalScorer(reference=...)``)
so that its per-episode results are comparable with the full audit; it then sees only the
episodes that arrived before each one, so novelty (nearest *earlier* episode) differs by
design and is not compared, and a duplicate group keeps the member that arrived first.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibra_engine.audit import audit_batch, measure_reference
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from calibra_engine.claims import load_claims
from calibra_engine.formats.detect import load_dataset
from calibra_engine.watch.scorer import IncrementalScorer
from tests.conftest import shared_dataset

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
CLAIMS = load_claims()
HDF5 = "robosuite_v1.0.1/robosuite/models/assets/demonstrations"
SHARED = (
    "g1_inspire_lerobot",
    "so101_bimanual_cloth/dataset",
    "piper_act_pickplace/dataset",
    "so101_record_test",
    "franka_teach_mcap",
    f"{HDF5}/door/panda/demo.hdf5",
    f"{HDF5}/lift/panda/demo.hdf5",
)
KEY_METRICS = (
    "jerk_spike_rate",
    "velocity_discontinuity_rate",
    "ldlj",
    "jitter_cv",
    "n_missing_steps",
    "idle_rate",
    "frozen_rate",
    "zeroed_rate",
    "n_dead_dims",
    "truncated",
    "short_episode",
    "near_duplicate_distance",
    "is_exact_duplicate",
    "is_duplicate",
)


def _kinds(episodes) -> list[list[str]]:
    return [sorted(f.kind for f in e.flags) for e in episodes]


def _three_drivers(batch):
    whole = audit_batch(batch, claims=CLAIMS, n_resamples=10)
    streamed = audit_streaming(
        BatchSource(batch),
        claims=CLAIMS,
        n_resamples=10,
        max_chunk_steps=max(int(batch.lengths.max()), batch.n_steps // 4),
        max_reference_episodes=batch.n_episodes,
        max_reference_steps=batch.n_steps,
    )
    scorer = IncrementalScorer(claims=CLAIMS, reference=measure_reference(batch))
    watched = [scorer.score(batch.select(np.array([p])))[0] for p in range(batch.n_episodes)]
    return whole, streamed, watched


DUPLICATE_KINDS = {"exact_duplicate", "near_duplicate"}
DUPLICATE_VALUES = {"near_duplicate_distance", "is_exact_duplicate", "is_duplicate"}


def _regrouped(report) -> np.ndarray:
    """Positions of groups whose kept member did not arrive first (watch cannot revise)."""
    position = {e.episode_index: p for p, e in enumerate(report.episodes)}
    out = np.zeros(len(report.episodes), bool)
    for group in report.duplicate_groups:
        if group.kept != group.members[0]:
            out[[position[m] for m in group.members]] = True
    return out


def assert_same_per_episode(batch) -> None:
    whole, streamed, watched = _three_drivers(batch)
    assert streamed.dataset["streaming"]["n_chunks"] >= 2 or batch.n_episodes < 4
    np.testing.assert_array_equal(streamed.verdicts, whole.verdicts)
    assert _kinds(streamed.episodes) == _kinds(whole.episodes)
    groups = [(g.kept, g.members) for g in whole.duplicate_groups]
    assert [(g.kept, g.members) for g in streamed.duplicate_groups] == groups
    np.testing.assert_allclose(  # float32 fingerprints across chunks
        [g.distance for g in streamed.duplicate_groups],
        [g.distance for g in whole.duplicate_groups],
        rtol=1e-6,
        atol=1e-9,
    )
    same = ~_regrouped(whole)
    watched_verdicts = np.array([w.result.verdict for w in watched])
    np.testing.assert_array_equal(watched_verdicts[same], whole.verdicts[same])
    watched_kinds = _kinds([w.result for w in watched])
    for position, kinds in enumerate(_kinds(whole.episodes)):
        if same[position]:
            assert watched_kinds[position] == kinds, position
        else:  # the same non-duplicate flags; the duplicate flag may sit on another member
            assert set(watched_kinds[position]) - DUPLICATE_KINDS == set(kinds) - DUPLICATE_KINDS
    for name in KEY_METRICS:
        if name not in whole.per_episode:
            continue
        expected = whole.per_episode[name]
        seen = np.array([w.values[name] for w in watched])
        if name in DUPLICATE_VALUES:  # float32 fingerprints; watch sees earlier episodes only
            np.testing.assert_allclose(streamed.per_episode[name], expected, rtol=1e-6)
            np.testing.assert_allclose(seen[same], expected[same], rtol=1e-6, atol=1e-12)
            continue
        # every other value is a function of the episode and the reference alone (its order
        # statistics are its own values): the same bits in every driver
        np.testing.assert_array_equal(streamed.per_episode[name], expected, err_msg=name)
        np.testing.assert_array_equal(seen, expected, err_msg=name)
    # all drivers fill every value the in-memory audit has
    assert set(streamed.per_episode) == set(whole.per_episode)
    assert set(watched[0].values) == set(whole.per_episode)


@pytest.mark.slow  # the 60-episode demo through three full drivers, watch one episode at a time
def test_three_drivers_agree_on_the_demo():
    batch = load_dataset(DEMO)
    assert_same_per_episode(batch)


@pytest.mark.real_data
@pytest.mark.parametrize("name", SHARED)
def test_three_drivers_agree_on_the_shared_datasets(name):
    assert_same_per_episode(load_dataset(shared_dataset(name)))
