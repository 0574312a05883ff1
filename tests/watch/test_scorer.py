import numpy as np
import pytest

from calibra_engine.batch import EpisodeBatch
from calibra_engine.errors import SchemaError
from calibra_engine.watch.scorer import IncrementalScorer
from tests.watch.session import FPS, faulty_episode, smooth_episode


def _batch(action, index, timestamp_s=None):
    n = action.shape[0]
    stamps = np.arange(n) / FPS if timestamp_s is None else timestamp_s
    return EpisodeBatch(
        action=action,
        state=None,
        timestamp_s=stamps,
        offsets=np.array([0, n]),
        episode_index=np.array([index]),
        fps_hz=FPS,
    )


def test_exact_and_near_copies_of_earlier_episodes_are_flagged():
    scorer = IncrementalScorer()
    for seed in range(8):
        assert scorer.score(_batch(smooth_episode(seed), seed))[0].result.verdict == "PASS"
    exact = scorer.score(_batch(smooth_episode(3), 8))[0]
    assert exact.result.verdict == "FAIL"
    assert [(f.kind, f.message) for f in exact.result.flags] == [
        ("exact_duplicate", "exact copy of episode 3 \u2014 drop it")
    ]
    near_action, _ = faulty_episode("near_duplicate", seed=20, twin=smooth_episode(5))
    near = scorer.score(_batch(near_action, 9))[0]
    # white noise of 0.2% of the range per step may also trip a jerk spike (WARN too)
    assert near.result.verdict == "WARN"
    (flag,) = [f for f in near.result.flags if f.kind == "near_duplicate"]
    assert flag.message.startswith("near-copy of episode 5 (distance 0.00")
    assert near.values["near_duplicate_distance"] < 0.02


def test_reference_refresh_schedule():
    # refresh when grown 25% or 20 episodes since, whichever first: at 1,2,3,4,5,7,9,12,15,19,24,30
    scorer = IncrementalScorer()
    refreshed_at = []
    for seed in range(30):
        before = scorer.n_refreshes
        scorer.score(_batch(smooth_episode(seed), seed))
        if scorer.n_refreshes > before:
            refreshed_at.append(seed + 1)
    assert refreshed_at == [1, 2, 3, 4, 5, 7, 9, 12, 15, 19, 24, 30]


def test_jerky_episode_fails_with_the_claim_advice():
    scorer = IncrementalScorer()
    for seed in range(10):
        scorer.score(_batch(smooth_episode(seed), seed))
    action = smooth_episode(10).copy()
    action[50:290:8, 0] += 0.5  # 30 isolated spikes in 300 steps
    scored = scorer.score(_batch(action, 10))[0]
    assert scored.result.verdict == "FAIL"
    assert scored.values["jerk_spike_rate"] > 0.02
    assert scored.result.flags[0].message.startswith("move more smoothly \u2014")
    summary = scorer.summary()
    assert summary.n_episodes == 11
    assert summary.verdict_counts["FAIL"] == 1
    low, high = summary.jerk_spike_rate_ci95
    assert low <= summary.jerk_spike_rate <= high


def test_a_different_action_width_is_an_error_naming_both():
    scorer = IncrementalScorer()
    scorer.score(_batch(smooth_episode(0), 0))
    with pytest.raises(SchemaError, match="action has 6 dims in the first batch and 4"):
        scorer.score(_batch(smooth_episode(1, n_dims=4), 1))


def _kinds(scored):
    return {f.kind for f in scored.result.flags}


def test_the_length_fence_counts_the_new_episode_like_the_full_audit():
    # Piper's first six lengths: against the first five alone (fence 295 steps) the 6th would
    # be "much shorter than the others"; the full audit of these six (fence 240.6) says not
    from calibra_engine.audit import audit_batch
    from calibra_engine.batch import concat_batches

    lengths = (274, 314, 304, 310, 305, 257)
    episodes = [_batch(smooth_episode(k, n_steps=n), k) for k, n in enumerate(lengths)]
    scorer = IncrementalScorer()
    watched = [scorer.score(e)[0] for e in episodes]
    full = audit_batch(concat_batches(episodes), dataset_metrics=False)
    assert "short_episode" not in _kinds(watched[5])
    assert [_kinds(w) for w in watched[4:]] == [
        {f.kind for f in e.flags} for e in full.episodes[4:]
    ]
    # a truncated recording is still short against the fence it is part of
    truncated = scorer.score(_batch(smooth_episode(6, n_steps=60), 6))[0]
    assert "short_episode" in _kinds(truncated)
