"""EpisodeBatch: a whole dataset as a few contiguous columns plus episode offsets."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import EpisodeError, SchemaError

__all__ = [
    "DatasetSource",
    "EpisodeBatch",
    "concat_batches",
    "gripper_dims",
    "offsets_from_lengths",
]


@dataclass(frozen=True)
class DatasetSource:
    """Where a batch came from.

    Attributes
    ----------
    format : str
        Adapter name: ``lerobot``, ``hdf5``, ``mcap``, ``rlds`` or ``synthetic``.
    path : str
        The path the user gave.
    version : str or None
        Source format version (``v2.1``, ``v3.0``, ``robosuite-1.x`` ...).
    control : str or None
        What the action commands, when the source declares it or the user says so
        (``load_dataset(control=...)``, ``--control``): ``position`` (absolute targets),
        ``delta`` (per-step offsets, e.g. robosuite OSC) or ``velocity``; None when unknown
        (treated as position). Under delta/velocity control an all-zero or repeated command
        means "hold still", so frozen and zeroed blocks are not faults there.
    """

    format: str
    path: str
    version: str | None = None
    control: str | None = None


def gripper_dims(names: Sequence[str]) -> list[int]:
    """Positions of the dimensions named as a gripper (the name contains "gripper", any case).

    The one naming rule the adapters (``extras["gripper"]``), the gripper events and the
    commanded trajectory (a gripper stays an open/close target) share.
    """
    return [d for d, name in enumerate(names) if "gripper" in name.lower()]


def offsets_from_lengths(lengths: Sequence[int] | NDArray[np.integer]) -> NDArray[np.int64]:
    """Episode offsets ``(n_episodes + 1,)`` from episode lengths."""
    lengths = np.asarray(lengths, dtype=np.int64)
    offsets = np.zeros(lengths.size + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    return offsets


def _readonly(array: NDArray) -> NDArray:
    array = np.ascontiguousarray(array)
    if array.flags.writeable:
        array = array.view()
        array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class EpisodeBatch:
    """All episodes of a dataset in flat per-step columns plus ``offsets``.

    Episode at position ``i`` (0..n_episodes-1) is rows ``offsets[i]:offsets[i+1]``.
    ``episode_index`` holds the source's own numbering (it may have gaps) and is what
    users see; a position into per-episode arrays is an *episode position*.

    Parameters
    ----------
    action : ndarray of shape (n_steps, n_action_dims), float32
    state : ndarray of shape (n_steps, n_state_dims), float32, or None
    timestamp_s : ndarray of shape (n_steps,), float64
        Seconds since each episode's start (or any origin). Not required to be
        monotonic: a clock going backwards is a *finding* (fault
        ``non_monotonic_timestamps``), not a load error.
    offsets : ndarray of shape (n_episodes + 1,), int64
    episode_index : ndarray of shape (n_episodes,), int64
    task_index : ndarray of shape (n_episodes,), int64, or None
    fps_hz : float or None
        Declared control frequency.
    timestamps_synthesized : bool
        True when ``timestamp_s`` was built from ``fps_hz`` (the source had none).
    action_names, state_names : tuple of str
    extras : mapping of str to ndarray of shape (n_steps, k)
        Optional per-step channels (e.g. ``gripper``).
    source : DatasetSource
    warnings : tuple of str
        Metadata/file disagreements found while loading.

    Raises
    ------
    EpisodeError
        An episode is empty or a column does not have one row per step.
    SchemaError
        A column has the wrong rank.
    """

    action: NDArray[np.float32]
    state: NDArray[np.float32] | None
    timestamp_s: NDArray[np.float64]
    offsets: NDArray[np.int64]
    episode_index: NDArray[np.int64]
    task_index: NDArray[np.int64] | None = None
    fps_hz: float | None = None
    timestamps_synthesized: bool = False
    action_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()
    extras: Mapping[str, NDArray] = field(default_factory=dict)
    source: DatasetSource = field(default_factory=lambda: DatasetSource("synthetic", "<memory>"))
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        put = object.__setattr__
        offsets = np.asarray(self.offsets)
        if offsets.ndim != 1 or offsets.size < 2 or offsets[0] != 0:
            raise EpisodeError(
                f"offsets must be 1-D, start at 0 and hold at least one episode; "
                f"found shape {offsets.shape} starting at {offsets[:1].tolist()}"
            )
        put(self, "offsets", _readonly(offsets.astype(np.int64, copy=False)))
        episode_index = np.asarray(self.episode_index, dtype=np.int64)
        if episode_index.shape != (self.n_episodes,):
            raise EpisodeError(
                f"episode_index must have one entry per episode ({self.n_episodes}); "
                f"found shape {episode_index.shape}"
            )
        put(self, "episode_index", _readonly(episode_index))
        lengths = np.diff(self.offsets)
        if (lengths <= 0).any():
            bad = int(np.flatnonzero(lengths <= 0)[0])
            raise EpisodeError(
                f"episode {int(episode_index[bad])} is empty (0 steps); every episode "
                "needs at least one step",
                episode_index=int(episode_index[bad]),
            )
        n_steps = int(self.offsets[-1])
        put(self, "action", self._column("action", self.action, np.float32, n_steps))
        if self.state is not None:
            put(self, "state", self._column("state", self.state, np.float32, n_steps))
        timestamp_s = np.asarray(self.timestamp_s, dtype=np.float64)
        if timestamp_s.shape != (n_steps,):
            raise SchemaError(
                f"timestamp_s must have shape ({n_steps},); found {timestamp_s.shape}"
            )
        put(self, "timestamp_s", _readonly(timestamp_s))
        if self.task_index is not None:
            task_index = np.asarray(self.task_index, dtype=np.int64)
            if task_index.shape != (self.n_episodes,):
                raise EpisodeError(
                    f"task_index must have shape ({self.n_episodes},); found {task_index.shape}"
                )
            put(self, "task_index", _readonly(task_index))
        extras = {
            name: self._column(name, values, None, n_steps) for name, values in self.extras.items()
        }
        put(self, "extras", MappingProxyType(extras))
        put(self, "action_names", self._names(self.action_names, self.action.shape[1], "action"))
        if self.state is not None:
            put(self, "state_names", self._names(self.state_names, self.state.shape[1], "state"))
        put(self, "warnings", tuple(self.warnings))

    @staticmethod
    def _column(name: str, values: NDArray, dtype: type | None, n_steps: int) -> NDArray:
        array = np.asarray(values, dtype=dtype)
        if array.ndim == 1:
            array = array[:, None]
        if array.ndim != 2:
            raise SchemaError(f"column '{name}' must be (n_steps, dim); found shape {array.shape}")
        if array.shape[0] != n_steps:
            raise SchemaError(
                f"column '{name}' must have one row per step ({n_steps}); found {array.shape[0]}"
            )
        return _readonly(array)

    @staticmethod
    def _names(names: Sequence[str], n_dims: int, column: str) -> tuple[str, ...]:
        names = tuple(str(n) for n in names)
        if len(names) != n_dims:
            return tuple(f"{column}_{i}" for i in range(n_dims))
        return names

    # -- shape facts -------------------------------------------------------------------------
    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        return int(self.offsets.size - 1)

    @property
    def n_steps(self) -> int:
        """Total number of steps over all episodes."""
        return int(self.offsets[-1])

    @cached_property
    def lengths(self) -> NDArray[np.int64]:
        """Steps per episode, shape (n_episodes,) (computed once; read-only)."""
        return _readonly(np.diff(self.offsets))

    @property
    def step_episode_position(self) -> NDArray[np.int64]:
        """Episode position of every step, shape (n_steps,)."""
        return np.repeat(np.arange(self.n_episodes, dtype=np.int64), self.lengths)

    @property
    def step_in_episode(self) -> NDArray[np.int64]:
        """Step number within its episode (0-based), shape (n_steps,)."""
        return np.arange(self.n_steps, dtype=np.int64) - np.repeat(self.offsets[:-1], self.lengths)

    def position_of(self, episode_index: int) -> int:
        """Episode position for a source ``episode_index``.

        Raises
        ------
        EpisodeError
            No episode has that index.
        """
        hits = np.flatnonzero(self.episode_index == episode_index)
        if hits.size == 0:
            raise EpisodeError(
                f"no episode {episode_index}; this dataset has episodes "
                f"{int(self.episode_index.min())}..{int(self.episode_index.max())}",
                episode_index=episode_index,
            )
        return int(hits[0])

    def episode_rows(self, position: int) -> slice:
        """Row slice of the episode at ``position``."""
        return slice(int(self.offsets[position]), int(self.offsets[position + 1]))

    # -- subsets ------------------------------------------------------------------------------
    def select(self, episode_positions: Sequence[int] | NDArray[np.integer]) -> EpisodeBatch:
        """A new batch holding the episodes at ``episode_positions``, in that order."""
        positions = np.asarray(episode_positions, dtype=np.int64)
        if positions.size == 0:
            raise EpisodeError("cannot select zero episodes")
        lengths = self.lengths[positions]
        starts = self.offsets[:-1][positions]
        new_offsets = offsets_from_lengths(lengths)
        rows = np.arange(int(new_offsets[-1]), dtype=np.int64) - np.repeat(
            new_offsets[:-1] - starts, lengths
        )
        return replace(
            self,
            action=self.action[rows],
            state=None if self.state is None else self.state[rows],
            timestamp_s=self.timestamp_s[rows],
            offsets=new_offsets,
            episode_index=self.episode_index[positions],
            task_index=None if self.task_index is None else self.task_index[positions],
            extras={name: values[rows] for name, values in self.extras.items()},
        )

    def with_warnings(self, *messages: str) -> EpisodeBatch:
        """A copy with ``messages`` appended to ``warnings``."""
        return replace(self, warnings=(*self.warnings, *messages))


def concat_batches(batches: Sequence[EpisodeBatch]) -> EpisodeBatch:
    """Concatenate batches with identical column layouts (episodes in order)."""
    if not batches:
        raise EpisodeError("cannot concatenate zero batches")
    first = batches[0]
    for other in batches[1:]:
        if other.action.shape[1] != first.action.shape[1]:
            raise SchemaError(
                f"action has {first.action.shape[1]} dims in the first batch and "
                f"{other.action.shape[1]} in another"
            )
    has_state = all(b.state is not None for b in batches)
    lengths = np.concatenate([b.lengths for b in batches])
    common_extras = set(first.extras).intersection(*(b.extras for b in batches[1:]))
    return replace(
        first,
        action=np.concatenate([b.action for b in batches]),
        state=np.concatenate([b.state for b in batches]) if has_state else None,
        timestamp_s=np.concatenate([b.timestamp_s for b in batches]),
        offsets=offsets_from_lengths(lengths),
        episode_index=np.concatenate([b.episode_index for b in batches]),
        task_index=(
            np.concatenate([b.task_index for b in batches])
            if all(b.task_index is not None for b in batches)
            else None
        ),
        extras={k: np.concatenate([b.extras[k] for b in batches]) for k in sorted(common_extras)},
        timestamps_synthesized=all(b.timestamps_synthesized for b in batches),
        warnings=tuple(w for b in batches for w in b.warnings),
    )
