"""A dimension that never moves is reported once, as a dataset warning, by in-memory and streamed audits."""

from __future__ import annotations

import numpy as np

from calibra_engine.audit import audit_batch
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from tests.strategies import batch_from_episodes, smooth_actions


def _batch(static: bool):
    rng = np.random.default_rng(3)
    episodes = []
    for _ in range(8):
        action = smooth_actions(rng, 120, 3)
        if static:
            action[:, 1] = 0.25  # one dimension held constant everywhere
        episodes.append(action.astype(np.float32))
    return batch_from_episodes(episodes, action_names=("a", "b", "c"))


def test_a_static_dimension_is_one_dataset_warning_in_both_drivers():
    batch = _batch(static=True)
    expected = (
        "1 static action dimension(s) never move beyond float32 rounding: b "
        "(reported here once, not as a per-episode fault)"
    )
    whole = audit_batch(batch, n_resamples=10)
    assert expected in whole.dataset["warnings"]
    streamed = audit_streaming(BatchSource(batch), n_resamples=10, max_chunk_steps=400)
    assert streamed.dataset["streaming"]["n_chunks"] >= 2
    assert streamed.dataset["warnings"] == whole.dataset["warnings"]
    assert "dead_dimension" not in whole.flag_counts()


def test_no_warning_when_every_dimension_moves():
    assert not any(
        "static" in w for w in audit_batch(_batch(False), n_resamples=10).dataset["warnings"]
    )
