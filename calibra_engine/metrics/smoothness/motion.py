"""The motion a command asks for: the action itself, or what delta/velocity commands add up to.

Jerk, velocity jumps and LDLJ are properties of a trajectory. A position target is one; a
per-step delta or a velocity command is that trajectory's step, so the audit judges it by
the trajectory it integrates to (:func:`commanded_motion`): every smoothness rule and scale,
argued and measured on positions (docs/metrics.md), then reads delta data exactly as it reads
the positions those deltas came from. The running sum turns a command's blip into the step
of the position it commands, and its third difference is the command's second.

A position target stored as an angle on a circle (±π, 0..360°) is the same trajectory written
with a cut; across the cut it jumps a whole turn. The trajectory it commands is the angle read
unwrapped (:mod:`calibra_engine.metrics.angles`). Likewise a rotation vector or a quaternion
that switches to the other name of the same rotation (:mod:`calibra_engine.metrics.rotations`)
is read on one name per episode.

Gripper dimensions (named ``gripper``, as the HDF5 adapter names them) are kept as they are:
arm controllers that take deltas or velocities (robosuite's OSC, IK and joint controllers,
LIBERO, Bridge) take the gripper as an open/close target, so its command already is the
position it asks for.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calibra_engine.batch import EpisodeBatch, gripper_dims
from calibra_engine.metrics._segments import episode_cumsum, memo, offsets_key
from calibra_engine.metrics.angles import angle_wraps, unwrapped_angles
from calibra_engine.metrics.rotations import rotation_flips, unflipped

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

    Under position control, rotation groups that flip name (:func:`rotation_flips`) are read
    on one name and the action dimensions that wrap (:func:`angle_wraps`: an angle crossing
    its cut) unwrapped, within each episode; every other value is kept. With neither, the
    result is ``batch`` itself.

    Parameters
    ----------
    batch : EpisodeBatch

    Returns
    -------
    EpisodeBatch
        Same episodes, offsets, clock and names.
    """
    if batch.source.control not in VELOCITY_CONTROLS:
        return _unwrapped(batch)
    position = np.array(batch.action, dtype=np.float64)  # the one float64 copy, summed in place
    finite = np.isfinite(position)
    position[~finite] = 0.0
    episode_cumsum(position, batch.offsets)
    position[~finite] = np.nan
    gripper = gripper_dims(batch.action_names)
    position[:, gripper] = batch.action[:, gripper]  # an open/close target under any arm control
    return replace(
        batch,
        action=position.astype(np.float32),
        state=None,
        source=replace(batch.source, control="position"),
    )


def _unwrapped(batch: EpisodeBatch) -> EpisodeBatch:
    """``batch`` with its rotations on one name and its angles unwrapped (or ``batch`` itself)."""
    flips = rotation_flips(batch.action, batch.offsets)
    wraps = angle_wraps(batch.action, batch.offsets)
    if not wraps.any and not flips.groups:
        return batch

    def unwrap():  # one copy per batch: the reference and the scoring read the same array
        action = np.array(batch.action, dtype=np.float64)
        unflipped(action, batch.offsets, flips)
        action = unwrapped_angles(action, batch.offsets, wraps).astype(np.float32)
        action.flags.writeable = False
        return action

    action = memo(batch.action, ("unwrapped", offsets_key(batch.offsets)), unwrap)
    return replace(batch, action=action)
