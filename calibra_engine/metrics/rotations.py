"""Rotations stored with two names: rotation vectors that flip at π, quaternions that flip sign.

Every rotation has two rotation vectors once its angle reaches π (r and r - 2π r/|r|, the
same turn about the opposite axis) and two unit quaternions (q and -q). A converter that
keeps the angle in [0, π] or the quaternion's w ≥ 0 switches between the two as the
rotation passes that point: an end effector pointing down (a half turn from a base frame
pointing up, the default pose of robosuite's and many arms' grippers) stored as a rotation
vector flips all three components between ±π-ish values at every wobble. The switch is a
change of name, not of pose; smoothness reads the pose.

**Rule** (per episode, consecutive dims; no dataset context, so every driver reads each
episode alike): a group of dims (three for a rotation vector, four for a quaternion) has a
*flip* at a step when

1. every finite step of the episode is a valid member: a rotation vector of angle at most 2π
   (0.1% slack), or a unit quaternion (norm within 1%);
2. the step's change is more than ``BIG`` (π for a rotation vector: half a turn; 1 for a unit
   quaternion: over 120° of rotation) — no pose turns that far in one step;
3. the other name of the new value is within ``NEAR`` of the previous value (π/2; 0.5) and
   nearer than reading each dim as an angle wrapping on its own would make it
   (:mod:`calibra_engine.metrics.angles`): the switch explains the step.

Between an odd and the next even flip the episode is on the other name; :func:`unflipped`
writes it there, so the group is continuous from the episode's first value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.metrics._order_stats import segment_extent
from calibra_engine.metrics._segments import (
    episode_cumsum,
    memo,
    offsets_key,
    step_diff,
    step_episode,
)

__all__ = ["KINDS", "RotationFlips", "rotation_flips", "unflipped"]

TURN = 2.0 * np.pi
NORM_SLACK = {"rotation_vector": 1e-3, "quaternion": 1e-2}  # of the bound (2π) or of 1
KINDS = {"rotation_vector": 3, "quaternion": 4}  # kind -> dims in a group
BIG = {"rotation_vector": np.pi, "quaternion": 1.0}
NEAR = {"rotation_vector": 0.5 * np.pi, "quaternion": 0.5}


@dataclass(frozen=True)
class RotationFlips:
    """The flips of the rotation groups of one (n_steps, d) column, chosen episode by episode.

    Attributes
    ----------
    groups : tuple of (str, int)
        (kind, first dim) of every group read as a rotation in some episode; its dims are
        first .. first + size - 1.
    n_episodes : tuple of int
        Episodes in which each group is read as a rotation (and flips).
    rows : tuple of ndarray of int64
        Per group, the steps (rows) of its flips in those episodes, ascending.
    taken : ndarray of shape (n_episodes, d), bool
        The dims that belong to a group read as a rotation, per episode (the single-angle
        rule of :mod:`calibra_engine.metrics.angles` leaves them alone there).
    """

    groups: tuple[tuple[str, int], ...]
    n_episodes: tuple[int, ...]
    rows: tuple[NDArray[np.int64], ...]
    taken: NDArray[np.bool_]

    @property
    def dims(self) -> NDArray[np.int64]:
        """Every dim read as part of a rotation in some episode, ascending."""
        return np.flatnonzero(self.taken.any(axis=0))


def _other_name(kind: str, value: NDArray[np.float64]) -> NDArray[np.float64]:
    """The other representation of each row of ``value`` (m, size) of one rotation."""
    if kind == "quaternion":
        return -value
    norm = np.linalg.norm(value, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, value - TURN * value / norm, value)


def _valid(kind: str, norm: NDArray[np.float64]) -> NDArray[np.bool_]:
    with np.errstate(invalid="ignore"):
        if kind == "quaternion":
            return np.abs(norm - 1.0) <= NORM_SLACK[kind]
        return norm <= TURN * (1.0 + NORM_SLACK[kind])


def _group_flips(
    kind: str, values: NDArray, offsets: NDArray[np.int64], first: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Rows where the group at ``first`` flips (the module docstring's rule), and each flip's
    distance between the previous and the new value under the other name (its misfit)."""
    group = np.asarray(values[:, first : first + KINDS[kind]], dtype=np.float64)
    norm = np.linalg.norm(group, axis=1)
    invalid = ~_valid(kind, norm) & np.isfinite(norm)
    episode = step_episode(offsets)
    bad_episode = np.zeros(offsets.size - 1, bool)
    bad_episode[episode[invalid]] = True
    change = step_diff(group, offsets)
    with np.errstate(invalid="ignore"):
        big = np.linalg.norm(change, axis=1) > BIG[kind]
    rows = np.flatnonzero(big & ~bad_episode[episode])
    if not rows.size:
        return rows, np.zeros(0)
    previous, current = group[rows - 1], group[rows]
    switched = np.fmax(
        np.linalg.norm(_other_name(kind, current) - previous, axis=1),
        np.linalg.norm(_other_name(kind, previous) - current, axis=1),
    )
    step = change[rows]
    wrapped = np.linalg.norm(step - TURN * np.round(step / TURN), axis=1)  # each dim an angle
    flip = (switched <= NEAR[kind]) & (switched < wrapped)
    return rows[flip], switched[flip]


def rotation_flips(values: NDArray, offsets: NDArray[np.int64]) -> RotationFlips:
    """:class:`RotationFlips` of ``values`` (module docstring's rule); remembered per column.

    Within an episode groups do not overlap: the one with the most flips there wins (on a
    tie, the one the other name fits best: a quaternion's neighbour dim of about zero also
    makes a unit 4-vector), then the next among the rest. Ordinary data costs one pass over
    its steps: a flip needs a change of over BIG/√size on some dim (no joint or command of
    the shared datasets but servo ticks moves that far), and only then are the groups'
    norms read, all at once.
    """
    return memo(values, ("rotation_flips", offsets_key(offsets)), lambda: _flips(values, offsets))


_CHUNK_ENTRIES = 1 << 21  # steps x dims per pass of the necessary tests (16 MB of float64)
_REACH = min(BIG[kind] / np.sqrt(size) for kind, size in KINDS.items())


def _sliding(square: NDArray[np.float64], size: int) -> NDArray[np.float64]:
    """Sums of ``square`` (m, d) over every ``size`` consecutive dims: (m, d - size + 1)."""
    total = np.zeros((square.shape[0], square.shape[1] + 1))
    np.cumsum(square, axis=1, out=total[:, 1:])
    return total[:, size:] - total[:, :-size]


def _possible_groups(values: NDArray, offsets: NDArray[np.int64]) -> dict[str, set[int]]:
    """First dims of the groups that pass necessary conditions of a flip at some step.

    A flip's step changes the group by over BIG, between two valid members whose other
    names lie within NEAR: |r_t| + |r_t-1| >= 2π - NEAR for rotation vectors (the triangle
    inequality), |q_t + q_t-1| <= NEAR for quaternions. Tested for every group at once, in
    chunks of rows, on the rows where some dim changes by over BIG/√size, in the episodes
    where some dim spans that much (the extent is already measured for the dead dims).
    """
    out: dict[str, set[int]] = {kind: set() for kind in KINDS}
    high, low, _ = segment_extent(values, offsets)
    with np.errstate(invalid="ignore"):
        spans = ((high - low) > _REACH).any(axis=1)
    if not spans.any():
        return out
    row_spans = np.repeat(spans, np.diff(offsets))
    row_spans[offsets[:-1]] = False  # a first step has no change
    n_steps, n_dims = values.shape
    rows_per_chunk = max(1, _CHUNK_ENTRIES // max(n_dims, 1))
    for start in range(1, n_steps, rows_per_chunk):  # loop over chunks of rows
        stop = min(start + rows_per_chunk, n_steps)
        if not row_spans[start:stop].any():
            continue
        with np.errstate(invalid="ignore"):  # in the column's dtype: a view, one temporary
            moved = (np.abs(values[start:stop] - values[start - 1 : stop - 1]) > _REACH).any(axis=1)
        moved &= row_spans[start:stop]
        if not moved.any():
            continue
        at = start + np.flatnonzero(moved)
        now = np.asarray(values[at], dtype=np.float64)
        before = np.asarray(values[at - 1], dtype=np.float64)
        for kind, size in KINDS.items():
            if n_dims < size:
                continue
            with np.errstate(invalid="ignore"):
                change = _sliding((now - before) ** 2, size) > BIG[kind] ** 2
                norm_now = np.sqrt(_sliding(now**2, size))
                norm_before = np.sqrt(_sliding(before**2, size))
                valid = _valid(kind, norm_now) & _valid(kind, norm_before)
                if kind == "quaternion":
                    near = _sliding((now + before) ** 2, size) <= NEAR[kind] ** 2
                else:
                    near = norm_now + norm_before >= TURN - NEAR[kind]
            out[kind].update(np.flatnonzero((change & valid & near).any(axis=0)).tolist())
    return out


def _flips(values: NDArray, offsets: NDArray[np.int64]) -> RotationFlips:
    n_episodes = offsets.size - 1
    taken = np.zeros((n_episodes, values.shape[1] if values.ndim == 2 else 0), bool)
    if values.ndim != 2 or not values.shape[0]:
        return RotationFlips((), (), (), taken)
    episode = step_episode(offsets)
    found = []  # (kind, first, rows, misfits) of every group that flips somewhere
    for kind, firsts in _possible_groups(values, offsets).items():
        for first in sorted(firsts):  # loop over groups that can flip only
            rows, misfit = _group_flips(kind, values, offsets, first)
            if rows.size:
                found.append((kind, first, rows, misfit))
    if not found:
        return RotationFlips((), (), (), taken)
    count = np.array([np.bincount(episode[f[2]], minlength=n_episodes) for f in found])
    misfit = np.array([np.bincount(episode[f[2]], f[3], minlength=n_episodes) for f in found])
    chosen = count > 0
    firsts = np.array([f[1] for f in found])
    contested = np.flatnonzero(chosen.sum(axis=0) > 1)
    for e in contested:  # loop over the episodes where two groups flip, only
        taken_e = np.zeros(values.shape[1], bool)
        for g in np.lexsort((firsts, misfit[:, e], -count[:, e])):
            dims = slice(found[g][1], found[g][1] + KINDS[found[g][0]])
            chosen[g, e] = count[g, e] > 0 and not taken_e[dims].any()
            taken_e[dims] |= chosen[g, e]
    groups, counts, kept = [], [], []
    for g, (kind, first, rows, _) in enumerate(found):
        if chosen[g].any():
            taken[chosen[g], first : first + KINDS[kind]] = True
            groups.append((kind, first))
            counts.append(int(chosen[g].sum()))
            kept.append(rows[chosen[g, episode[rows]]])
    return RotationFlips(tuple(groups), tuple(counts), tuple(kept), taken)


def unflipped(
    values: NDArray[np.float64], offsets: NDArray[np.int64], flips: RotationFlips
) -> NDArray[np.float64]:
    """``values`` (float64, changed in place and returned) with every group on one name per episode.

    A step after an odd number of flips in its episode takes the other name of its value.
    """
    for (kind, first), rows in zip(flips.groups, flips.rows, strict=True):
        flips_so_far = np.zeros(values.shape[0], np.int64)
        flips_so_far[rows] = 1
        odd = np.flatnonzero(episode_cumsum(flips_so_far, offsets) % 2 == 1)
        dims = slice(first, first + KINDS[kind])
        values[odd, dims] = _other_name(kind, values[odd, dims])
    return values
