"""Dataset warnings: what the verdicts rest on, said once in the report's ``dataset`` block.

Each builder returns a list of sentences (empty when there is nothing to say) and changes no
verdict: static dimensions and too few episodes (:func:`reference_warnings`), frozen or
zeroed blocks judged under an undeclared control mode (:func:`control_warnings`), commands
held between slower updates (:func:`hold_warnings`), angles that wrap around their circle
(:func:`angle_warnings`), timestamps that do not advance or come from a coarse clock
(:func:`clock_warnings`). The in-memory and the streamed audit both call them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from calibra_engine.audit.reference import AuditReference
from calibra_engine.batch import EpisodeBatch
from calibra_engine.metrics.angles import angle_wraps
from calibra_engine.metrics.clock import clock_grid, repeated_stamps
from calibra_engine.metrics.command_rate import command_hold
from calibra_engine.metrics.rotations import KINDS, rotation_flips
from calibra_engine.metrics.scales import DatasetScales
from calibra_engine.metrics.task import STABLE_REFERENCE_EPISODES
from calibra_engine.reports.report import EpisodeResult

__all__ = [
    "CONTROL_HINT_SHARE",
    "HOLD_STILL_FLAGS",
    "STABLE_REFERENCE_EPISODES",
    "angle_warnings",
    "clock_warnings",
    "control_warnings",
    "hold_warnings",
    "reference_warnings",
]


def _dim_name(names: Sequence[str], dim: int) -> str:
    """An action dim's name, ``action_<dim>`` when the source names fewer dims."""
    return names[dim] if dim < len(names) else f"action_{dim}"


def reference_warnings(
    reference: AuditReference, action_names: tuple[str, ...], n_episodes: int
) -> list[str]:
    """Dataset warnings about what episodes are judged against: static dims, too few episodes.

    Below :data:`STABLE_REFERENCE_EPISODES` episodes in the dataset, the checks that judge an
    episode against the others (length fences, dead dimensions, near copies, the step and
    jerk references) rest on fewer than four other episodes; they still run, and the report
    says so (docs/detection.md, "Tiny datasets").
    """
    out = []
    static = np.flatnonzero(reference.static_dims)
    if static.size:
        names = [_dim_name(action_names, d) for d in static]
        out.append(
            f"{static.size} static action dimension(s) never move beyond float32 rounding: "
            f"{', '.join(names)} (reported here once, not as a per-episode fault)"
        )
    if n_episodes == 1:
        out.append(
            "1 episode: there is no other episode to compare it with, so the length, "
            "dead-dimension and duplicate checks cannot fire and the step and jerk references "
            f"are its own (they are stable from {STABLE_REFERENCE_EPISODES} episodes)"
        )
    elif 1 < n_episodes < STABLE_REFERENCE_EPISODES:
        out.append(
            f"{n_episodes} episodes: the length, dead-dimension, duplicate, step and jerk "
            f"references compare each episode with {n_episodes - 1} "
            f"{'other' if n_episodes == 2 else 'others'}; treat those "
            "flags as provisional "
            f"(they are stable from {STABLE_REFERENCE_EPISODES} episodes)"
        )
    return out


HOLD_STILL_FLAGS = ("frozen_block", "zeroed_block")  # faults only for position targets
CONTROL_HINT_SHARE = 0.1  # from one flagged episode in ten, name the control assumption


def control_warnings(control: str | None, episodes: Sequence[EpisodeResult]) -> list[str]:
    """A dataset warning when frozen or zeroed blocks rest on an undeclared control mode.

    Both flags assume position targets (a held or all-zero target is a stalled command);
    for per-step deltas or velocities the same values mean "hold still", and they then
    turn up in many episodes. When the source does not say (``control`` None, as for every
    LeRobot dataset) and at least ``CONTROL_HINT_SHARE`` of the episodes carry one of these
    flags, the report names the assumption and the option that changes it; a stalled
    command in a few episodes of a position dataset (the demo's two) gets no such note.
    The note changes no verdict.
    """
    if control is not None or not episodes:
        return []
    n_flagged = sum(
        1 for e in episodes if e.flags and any(f.kind in HOLD_STILL_FLAGS for f in e.flags)
    )
    if n_flagged < CONTROL_HINT_SHARE * len(episodes):  # episodes >= 1: none flagged is below
        return []
    return [
        f"{n_flagged} of {len(episodes)} episodes have frozen or all-zero action blocks, judged "
        "as faults because the dataset does not declare what its actions command (taken as "
        "position targets); if they are per-step deltas or velocities, where a zero or "
        "repeated command holds the robot still, rerun with --control delta (or velocity)"
    ]


def hold_warnings(batch: EpisodeBatch, scales: DatasetScales) -> list[str]:
    """A dataset warning when the commands look held between slower updates.

    :func:`~calibra_engine.metrics.command_rate.command_hold`: most consecutive changes
    exactly k >= 2 steps apart. The stair steps are real (a policy trained at this rate
    learns them), so no verdict changes; the note says why jerk and velocity flags follow.
    """
    hold = command_hold(batch, scales=scales)
    if not hold.held:
        return []
    k = hold.steps
    rates = ""
    if batch.fps_hz:
        rates = f" (updates at {batch.fps_hz / k:.3g} Hz, logged at {batch.fps_hz:.3g} Hz)"
    return [
        f"the actions change every {k} steps ({hold.share:.0%} of consecutive changes are {k} "
        f"steps apart): each command looks held for {k} steps{rates}. Jerk-spike and "
        "velocity-jump flags then mark the holds' stair steps; to judge the motion itself, "
        f"keep one step in {k} or log the commands at the rate they change"
    ]


_CUTS = {"rad": "±π (radians)", "deg": "±180° or 0/360° (degrees)"}
_SWITCHES = {
    "rotation_vector": "is a rotation vector that switches name at a half turn",
    "quaternion": "is a unit quaternion that switches sign",
}


def angle_warnings(batch: EpisodeBatch) -> list[str]:
    """A dataset warning naming the action dims whose stored angle or rotation jumps in place.

    :func:`~calibra_engine.metrics.rotations.rotation_flips` (a rotation vector or quaternion
    group that switches to the other name of the same rotation) and
    :func:`~calibra_engine.metrics.angles.angle_wraps` (a step of over half a turn that is an
    ordinary step the short way round). The smoothness and idle checks read them
    continuously, so the jump is not a fault; the note says which dims and how often, so a
    real half-turn jump is not hidden silently.
    """
    if batch.source.control not in (None, "position"):
        return []  # delta and velocity commands are summed, never unwrapped
    flips = rotation_flips(batch.action, batch.offsets)
    wraps = angle_wraps(batch.action, batch.offsets)
    if not wraps.any and not flips.groups:
        return []
    n_total, names = batch.n_episodes, batch.action_names
    parts = [
        f"{_dim_name(names, first)}..{_dim_name(names, first + KINDS[kind] - 1)} "
        f"{_SWITCHES[kind]} "
        f"in {n_episodes} of {n_total} episodes"
        for (kind, first), n_episodes in zip(flips.groups, flips.n_episodes, strict=True)
    ]
    parts += [
        f"{_dim_name(names, dim)} wraps at {_CUTS[unit]} in {n_episodes} of {n_total} episodes"
        for dim, unit, n_episodes in zip(wraps.dims, wraps.units, wraps.n_episodes, strict=True)
    ]
    return [
        f"{wraps.dims.size + flips.dims.size} action dimension(s) store an angle or rotation "
        f"whose value jumps where the pose does not: {'; '.join(parts)}. Jerk, velocity-jump, "
        "LDLJ and idle checks read them continuously (the short way round), so such a jump "
        "of over half a turn in one step is not reported as a fault"
    ]


def _repeat_notes(batch: EpisodeBatch) -> list[str]:
    repeats = repeated_stamps(batch)
    out = []
    if repeats.n_frozen_episodes:
        out.append(
            f"the timestamps of {repeats.n_frozen_episodes} of {batch.n_episodes} episodes never "
            "change (every frame stamped at one time): those episodes carry no timing, so "
            "jitter and dropped frames cannot be measured there"
        )
    if repeats.n_intervals:
        out.append(
            f"{repeats.n_intervals} interval(s) in {repeats.n_episodes} episode(s) repeat the "
            "previous timestamp (Δt = 0: two frames stamped at one time); LeRobotDataset "
            "expects 1/fps between frames"
        )
    return out


def clock_warnings(batch: EpisodeBatch, scales: DatasetScales) -> list[str]:
    """Dataset warnings about the timestamps' clock: frozen or repeated stamps, a coarse tick.

    Episodes whose stamps never change and intervals of Δt = 0
    (:func:`~calibra_engine.metrics.clock.repeated_stamps`) are said once: no temporal
    metric flags them (a repeat is neither jitter nor a gap).

    A coarse tick: :func:`~calibra_engine.metrics.clock.clock_grid`: the intervals take a few values, all
    whole multiples of q >= 1% of the step. Rounding to q moves every interval by up to q,
    so ``jitter_cv`` then measures the clock as well as the loop; the note says so, and what
    to do if the frames were in fact regular. No verdict changes.
    """
    out = _repeat_notes(batch)
    grid = clock_grid(batch, scales.nominal_dt_s)
    if not grid.coarse:
        return out
    shown = ", ".join(f"{1e3 * v:.4g}" for v in grid.intervals_s[:4])
    more = ", ..." if len(grid.intervals_s) > 4 else ""
    note = (
        f"every timestamp is a multiple of {1e3 * grid.resolution_s:.4g} ms (the recording "
        f"clock's resolution, {grid.resolution_s / scales.nominal_dt_s:.0%} of the "
        f"{1e3 * scales.nominal_dt_s:.4g} ms step): the intervals take the values {shown}{more} "
        "ms, so timestamp jitter includes the clock's rounding; LeRobotDataset checks "
        "timestamps against 1/fps with tolerance_s = 1e-4 s by default. If the frames were "
        "captured regularly, store frame_index / fps as the timestamp"
    )
    return [*out, note]
