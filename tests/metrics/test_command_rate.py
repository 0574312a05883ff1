"""Held commands (zero-order hold): the gap between consecutive command changes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.audit import audit_batch
from calibra_engine.audit.streaming import BatchSource, audit_streaming
from calibra_engine.metrics.command_rate import HOLD_SHARE, CommandHold, command_hold
from tests.strategies import batch_from_episodes


def _walks(n_episodes: int = 6, n_steps: int = 90, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=(n_steps, 3)), axis=0) for _ in range(n_episodes)]


def _held(episodes: list[np.ndarray], k: int) -> list[np.ndarray]:
    return [np.repeat(e, k, axis=0) for e in episodes]


@given(st.integers(2, 8), st.integers(0, 2**32 - 1))
def test_a_stream_held_k_steps_changes_every_k_steps(k, seed):
    hold = command_hold(batch_from_episodes(_held(_walks(seed=seed), k)))
    assert hold == CommandHold(k, 1.0) and hold.held


def test_a_stream_logged_at_its_own_rate_changes_every_step():
    hold = command_hold(batch_from_episodes(_walks()))
    assert hold == CommandHold(1, 1.0) and not hold.held


def test_coarse_quantization_repeats_commands_irregularly_and_is_not_a_hold():
    # slow motion on a coarse grid: commands repeat for 1, 2, 3 ... steps, no one length
    episodes = [np.round(e / 8.0) for e in _walks(n_steps=400)]
    hold = command_hold(batch_from_episodes(episodes))
    assert hold.share < HOLD_SHARE and not hold.held


def test_still_dims_and_episode_edges_do_not_count():
    moving = _held(_walks(n_episodes=2), 3)
    still = [np.c_[e, np.full(len(e), 5.0)] for e in moving]  # a static dim never changes
    assert command_hold(batch_from_episodes(still)) == CommandHold(3, 1.0)
    assert command_hold(batch_from_episodes([np.zeros((5, 2))] * 3)) == CommandHold(0, 0.0)


@pytest.mark.parametrize("driver", ["memory", "streamed"])
def test_the_report_says_when_commands_are_held(driver):
    held = batch_from_episodes(_held(_walks(), 3), fps_hz=30.0)
    plain = batch_from_episodes(_walks(), fps_hz=30.0)

    def warnings(batch):
        if driver == "memory":
            report = audit_batch(batch, n_resamples=20)
        else:
            report = audit_streaming(BatchSource(batch), n_resamples=20)
        return [w for w in report.dataset["warnings"] if "held" in w]

    (note,) = warnings(held)
    assert note.startswith("the actions change every 3 steps (100% of consecutive changes")
    assert "updates at 10 Hz, logged at 30 Hz" in note
    assert warnings(plain) == []
