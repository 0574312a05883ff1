"""How often the commands change: a stream held between slower updates (zero-order hold).

A command stream logged at its own rate changes at every step while the robot moves, so two
consecutive changes are one step apart. One logged at k times the rate its commands update
at (a 10 Hz teleop topic resampled onto a 30 Hz camera clock, say) repeats every command for
k steps, and most of its changes are exactly k steps apart. Slow or coarsely quantized motion
also repeats commands, but irregularly: its gaps between changes spread over many lengths.

Measured on the shared datasets (`python -m benchmarks.bench_detection` data): the most
common gap is 1 step, for 96-100% of the gaps; held 2 or 4 steps, it is 2 or 4 for the same
96-100%; quantized to 1 unit (radians, OSC deltas), gaps are irregular (the most common
length holds 9-11% of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics._segments import rows_within
from calibra_engine.metrics.scales import DatasetScales, dataset_scales

__all__ = ["HOLD_SHARE", "CommandHold", "command_hold"]

HOLD_SHARE = 0.5  # held: most consecutive changes exactly k >= 2 steps apart


@dataclass(frozen=True)
class CommandHold:
    """The most common number of steps between two consecutive command changes.

    Attributes
    ----------
    steps : int
        That gap (1: the commands change at every step while they change); 0 when no
        episode changes its command twice.
    share : float
        Fraction of all the gaps (every episode's) that equal ``steps``.
    """

    steps: int
    share: float

    @property
    def held(self) -> bool:
        """Most changes are ``steps`` >= 2 apart: each command was held ``steps`` steps."""
        return self.steps >= 2 and self.share >= HOLD_SHARE


def command_hold(batch: EpisodeBatch, *, scales: DatasetScales | None = None) -> CommandHold:
    """:class:`CommandHold` of the action stream (a change: beyond float32 rounding on a dim).

    Static dimensions never count as changing. The gaps are counted within episodes only.
    """
    scales = dataset_scales(batch) if scales is None else scales
    n_dims = batch.action.shape[1]
    limit = np.where(scales.static("action", n_dims), np.inf, scales.noise("action", n_dims))
    changes = ~rows_within(batch.action, limit, steps=True)  # NaN counts as a change
    changes[batch.offsets[:-1][batch.lengths > 0]] = False  # a first step follows nothing
    at = np.flatnonzero(changes)
    episode = batch.step_episode_position[at]
    gaps = np.diff(at)[np.diff(episode) == 0]
    if gaps.size == 0:
        return CommandHold(0, 0.0)
    counts = np.bincount(gaps)
    steps = int(np.argmax(counts))
    return CommandHold(steps, float(counts[steps] / gaps.size))
