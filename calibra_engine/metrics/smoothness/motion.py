"""The motion a command asks for: the action itself, or what delta/velocity commands add up to.

Jerk, velocity jumps and LDLJ are properties of a trajectory. A position target is one; a
per-step delta or a velocity command is that trajectory's step, so the audit judges it by
the trajectory it integrates to (:func:`commanded_motion`): every smoothness rule and scale,
argued and measured on positions (docs/metrics.md), then reads delta data exactly as it reads
the positions those deltas came from. The running sum turns a command's blip into the step
of the position it commands, and its third difference is the command's second.

Gripper dimensions (named ``gripper``, as the HDF5 adapter names them) are kept as they are:
arm controllers that take deltas or velocities (robosuite's OSC, IK and joint controllers,
LIBERO, Bridge) take the gripper as an open/close target, so its command already is the
position it asks for.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calibra_engine.batch import EpisodeBatch

__all__ = ["VELOCITY_CONTROLS", "commanded_motion"]

VELOCITY_CONTROLS = ("delta", "velocity")  # DatasetSource.control values that are a motion's step


def commanded_motion(batch: EpisodeBatch) -> EpisodeBatch:
    """``batch`` whose action is the trajectory the commands produce (``batch`` itself for positions).

    Under delta or velocity control (``batch.source.control`` in :data:`VELOCITY_CONTROLS`)
    the action becomes its running sum within each episode, from the first command (in
    float64, stored as float32 like every action): x_t = a_0 + ... + a_t, except on the
    gripper dimensions (action names containing "gripper"), which stay. A non-finite
    command stays non-finite at its step and adds nothing to the later ones, so one NaN
    does not blank the rest of its episode. The state is dropped (the smoothness kernels
    read the action) and the control becomes position.

    Parameters
    ----------
    batch : EpisodeBatch

    Returns
    -------
    EpisodeBatch
        Same episodes, offsets, clock and names.
    """
    if batch.source.control not in VELOCITY_CONTROLS:
        return batch
    command = np.asarray(batch.action, dtype=np.float64)
    finite = np.isfinite(command)
    total = np.cumsum(np.where(finite, command, 0.0), axis=0)
    starts = batch.offsets[:-1]
    before = np.zeros((batch.n_episodes, command.shape[1]))  # the sum before each episode
    has_rows = batch.lengths > 0
    before[has_rows] = total[starts[has_rows]] - np.where(
        finite[starts[has_rows]], command[starts[has_rows]], 0.0
    )
    position = total - np.repeat(before, batch.lengths, axis=0)
    position[~finite] = np.nan
    gripper = [d for d, name in enumerate(batch.action_names) if "gripper" in name.lower()]
    position[:, gripper] = command[:, gripper]  # an open/close target under any arm control
    return replace(
        batch,
        action=position.astype(np.float32),
        state=None,
        source=replace(batch.source, control="position"),
    )
