"""Below five episodes the report says that the dataset-relative checks are provisional."""

from __future__ import annotations

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.audit.dataset_warnings import STABLE_REFERENCE_EPISODES
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from tests.strategies import batch_from_episodes, smooth_actions


def _batch(n_episodes: int):
    rng = np.random.default_rng(4)
    return batch_from_episodes([smooth_actions(rng, 90, 3) for _ in range(n_episodes)])


def _caveats(report) -> list[str]:
    return [w for w in report.dataset["warnings"] if "episode" in w.split(":")[0]]


@pytest.mark.parametrize(
    ("n_episodes", "expected"),
    [
        (1, "1 episode: there is no other episode to compare it with"),
        (
            2,
            "2 episodes: the length, dead-dimension, duplicate, step and jerk references "
            "compare each episode with 1 other;",
        ),
        (
            4,
            "4 episodes: the length, dead-dimension, duplicate, step and jerk references "
            "compare each episode with 3 others;",
        ),
    ],
)
def test_a_tiny_dataset_gets_one_caveat_in_both_drivers(n_episodes, expected):
    batch = _batch(n_episodes)
    whole = audit_batch(batch, n_resamples=10)
    (caveat,) = _caveats(whole)
    assert caveat.startswith(expected)
    assert f"stable from {STABLE_REFERENCE_EPISODES} episodes" in caveat
    streamed = audit_streaming(BatchSource(batch), n_resamples=10, max_chunk_steps=100)
    assert streamed.dataset["warnings"] == whole.dataset["warnings"]


def test_five_episodes_need_no_caveat():
    assert _caveats(audit_batch(_batch(STABLE_REFERENCE_EPISODES), n_resamples=10)) == []
