"""MCAP adapter: robot recordings with JSON or ROS 2 joint channels as an EpisodeBatch.

One ``.mcap`` file is one episode; a directory is searched recursively and its files are
episodes 0.. in sorted relative-path order.

- Channels. JSON (``message_encoding == "json"``): the per-step vector is the first array
  field among ``position``, ``joint_positions``, ``positions``, ``data``, ``values`` (from the
  jsonschema ``properties``, else from the first message). ROS 2 CDR (schema encoding
  ``ros2msg``): only ``sensor_msgs/msg/JointState`` (``position``, names from ``name``), decoded
  with ``mcap_ros2.decoder.DecoderFactory``; other CDR types are listed in the error.
- Topics. Action: ``action_key``, else the first topic (by name) containing ``action`` or
  ``command``. State: ``state_key``, else a JointState topic, else one whose name contains
  ``state`` or ``joint``. Without an action topic the joint states are also the action column
  (with a warning).
- Time. Steps are the action messages. Both topics use ``header.stamp`` when every message of
  both has a non-zero stamp, else ``log_time``; ns become float64 seconds from the episode's
  first step. Each step takes the latest state at or before it (``np.searchsorted``); steps
  before the first state take the first. ``fps_hz`` is None unless a metadata record declares
  ``fps_hz``/``fps``/``control_freq``/``control_frequency``/``rate_hz``;
  ``timestamps_synthesized`` is False.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import McapReader, NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import DatasetError, EpisodeError, SchemaError
from calibra_engine.formats.mcap_topics import (
    SUPPORTED_CDR_TYPES,
    VECTOR_FIELDS,
    Topic,
    choose_topics,
    usable_topics,
)

__all__ = ["MCAP_MAGIC", "SUPPORTED_CDR_TYPES", "is_mcap", "load_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FPS_KEYS = ("fps_hz", "fps", "control_freq", "control_frequency", "rate_hz")
_READ_ERRORS = (McapError, OSError, EOFError, struct.error, ValueError, KeyError, IndexError)


@dataclass(frozen=True)
class _Series:
    log_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64] | None  # None when any message lacks a header stamp
    values: NDArray[np.float64]
    names: tuple[str, ...]


@dataclass(frozen=True)
class _Episode:
    action: NDArray[np.float64]
    state: NDArray[np.float64] | None
    timestamp_s: NDArray[np.float64]
    action_names: tuple[str, ...]
    state_names: tuple[str, ...]
    fps_hz: float | None
    profile: str
    warnings: tuple[str, ...]


def is_mcap(path: str | Path) -> bool:
    """True for an ``.mcap`` file (by suffix or magic) or a directory holding ``*.mcap`` files."""
    path = Path(path)
    if path.is_dir():
        return bool(_mcap_files(path))
    if not path.is_file():
        return False
    with open(path, "rb") as stream:
        return path.suffix.lower() == ".mcap" or stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def load_mcap(
    path: str | Path,
    *,
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> EpisodeBatch:
    """Load MCAP recordings (one episode per file) into an EpisodeBatch.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file, or a directory searched recursively for them.
    action_key : str, optional
        Topic carrying the action (e.g. ``/action``). Default: see module docstring.
    state_key : str, optional
        Topic carrying the state (e.g. ``/joint_states``).
    progress : callable(done, total), optional
        Called after each file with the files read so far and their total.

    Returns
    -------
    EpisodeBatch
        ``action`` (n_steps, n_action_dims) float32, one row per action message;
        ``timestamp_s`` (n_steps,) float64 seconds from each episode's first step.

    Raises
    ------
    DatasetError
        A file is truncated or not MCAP, or the directory holds no ``.mcap`` file.
    SchemaError
        No usable channel (the message lists topics and schemas), an unsupported CDR type on a
        requested topic, or vector widths that differ between messages or files.
    EpisodeError
        The action topic of a file holds no message.
    """
    root = Path(path)
    files = _mcap_files(root) if root.is_dir() else [root]
    if not files:
        raise DatasetError(f"expected *.mcap files in directory {root}; found none", path=root)
    base = root if root.is_dir() else root.parent
    episodes = []
    for done, file in enumerate(files, start=1):
        rel = file.relative_to(base).as_posix()
        episode = _load_episode(file, rel, action_key, state_key, episode_index=done - 1)
        _check_width(episodes, episode, rel, rel_first=files[0].relative_to(base).as_posix())
        episodes.append(episode)
        if progress is not None:
            progress(done, len(files))
    return _assemble(episodes, root)


def _mcap_files(directory: Path) -> list[Path]:
    found = [p for p in directory.rglob("*.mcap") if p.is_file()]
    return sorted(found, key=lambda p: p.relative_to(directory).as_posix())


def _load_episode(
    file: Path, rel: str, action_key: str | None, state_key: str | None, *, episode_index: int
) -> _Episode:
    if not file.is_file():
        raise DatasetError(f"expected an MCAP file at {rel}; found none", path=file)
    with open(file, "rb") as stream:
        try:
            reader = _reader_factory(stream)
            topics, found = usable_topics(reader)
            action, state, warnings = choose_topics(topics, found, rel, action_key, state_key)
            series = _read_series(reader(), [t for t in (action, state) if t is not None], rel)
            fps_hz = _declared_fps(reader())
            profile = reader().get_header().profile
        except _READ_ERRORS as err:
            raise DatasetError(
                f"expected a readable MCAP file; {rel} is truncated or corrupt "
                f"({type(err).__name__}: {err})",
                path=file,
            ) from err
    action_series = series[action.name] if action is not None else series[state.name]
    if action_series.values.shape[0] == 0:
        topic = action.name if action is not None else state.name
        raise EpisodeError(
            f"expected at least one message on {topic} in {rel}; found 0",
            episode_index=episode_index,
        )
    state_series = series[state.name] if state is not None else None
    if state_series is not None and state_series.values.shape[0] == 0:
        warnings.append(f"{rel}: state topic {state.name} has no messages; no state column")
        state_series = None
    return _align(action_series, state_series, rel, fps_hz, profile, warnings)


def _reader_factory(stream: BinaryIO) -> Callable[[], McapReader]:
    """Readers for the passes over ``stream``: the indexed reader, or a fresh linear one each
    time when the summary does not repeat the channels (the indexed reader cannot use it)."""
    indexed = make_reader(stream, validate_crcs=True)
    summary = indexed.get_summary()
    if summary is not None and summary.channels:
        return lambda: indexed

    def linear() -> McapReader:
        stream.seek(0)
        return NonSeekingReader(stream, validate_crcs=True)

    return linear


def _get(message: Any, key: str) -> Any:
    return message.get(key) if isinstance(message, dict) else getattr(message, key, None)


def _read_series(reader: McapReader, topics: list[Topic], rel: str) -> dict[str, _Series]:
    by_name = {t.name: t for t in topics}
    decoders: dict[str, Callable[[bytes], Any]] = {}
    factory = DecoderFactory()
    fields = {t.name: t.field for t in topics}
    rows: dict[str, tuple[list[int], list[int], list[Any]]] = {n: ([], [], []) for n in by_name}
    names: dict[str, Any] = {}
    for schema, channel, record in reader.iter_messages(topics=list(by_name)):
        log_ns, stamp_ns, vectors = rows[channel.topic]
        if by_name[channel.topic].encoding == "cdr":
            if channel.topic not in decoders:
                decoders[channel.topic] = factory.decoder_for("cdr", schema)
            message = decoders[channel.topic](record.data)
        else:
            message = _parse_json(record.data, channel.topic, len(log_ns), rel)
        if fields[channel.topic] is None:  # no schema: the first message decides the field
            fields[channel.topic] = next(
                (f for f in VECTOR_FIELDS if isinstance(_get(message, f), list)), ""
            )
        field = fields[channel.topic]
        vectors.append(_get(message, field) if field else None)
        log_ns.append(record.log_time)
        stamp_ns.append(_stamp_ns(message))
        names.setdefault(channel.topic, _get(message, "name"))
    return {n: _series(n, *rows[n], names.get(n), rel) for n in by_name}


def _parse_json(data: bytes, topic: str, position: int, rel: str) -> Any:
    try:
        return json.loads(data)
    except ValueError as err:
        raise SchemaError(
            f"expected JSON messages on {topic} in {rel}; message {position} does not parse ({err})"
        ) from err


def _stamp_ns(message: Any) -> int:
    """``header.stamp`` in ns, or 0 when the message has none."""
    stamp = _get(_get(message, "header"), "stamp")
    seconds, nanoseconds = _get(stamp, "sec"), _get(stamp, "nanosec")
    if isinstance(seconds, int) and isinstance(nanoseconds, int):
        return seconds * 1_000_000_000 + nanoseconds
    return 0


def _series(
    topic: str,
    log_ns: list[int],
    stamp_ns: list[int],
    vectors: list[Any],
    names: Any,
    rel: str,
) -> _Series:
    widths = [len(v) if isinstance(v, list | tuple) else -1 for v in vectors]
    if -1 in widths:
        raise SchemaError(
            f"expected an array field ({', '.join(VECTOR_FIELDS)}) in every message on {topic} "
            f"in {rel}; message {widths.index(-1)} has none"
        )
    if len(set(widths)) > 1:
        first_change = next(i for i, w in enumerate(widths) if w != widths[0])
        raise SchemaError(
            f"expected the same number of values in every message on {topic} in {rel}; found "
            f"{widths[0]} then {widths[first_change]} at message {first_change}"
        )
    try:
        values = np.asarray(vectors, dtype=np.float64).reshape(
            len(vectors), widths[0] if widths else 0
        )
    except (TypeError, ValueError) as err:
        raise SchemaError(f"expected numbers in the arrays on {topic} in {rel}; {err}") from err
    stamps = np.asarray(stamp_ns, dtype=np.int64)
    valid_names = isinstance(names, list | tuple) and widths and len(names) == widths[0]
    return _Series(
        log_ns=np.asarray(log_ns, dtype=np.int64),
        stamp_ns=stamps if stamps.size and (stamps > 0).all() else None,
        values=values,
        names=tuple(str(n) for n in names) if valid_names else (),
    )


def _declared_fps(reader: McapReader) -> float | None:
    for record in reader.iter_metadata():
        for key in _FPS_KEYS:
            try:
                value = float(record.metadata.get(key, "nan"))
            except ValueError:
                continue
            if np.isfinite(value) and value > 0:
                return value
    return None


def _align(
    action: _Series,
    state: _Series | None,
    rel: str,
    fps_hz: float | None,
    profile: str,
    warnings: list[str],
) -> _Episode:
    use_stamps = action.stamp_ns is not None and (state is None or state.stamp_ns is not None)
    action_ns = action.stamp_ns if use_stamps else action.log_ns
    state_values = None
    if state is not None and state is not action:
        state_ns = state.stamp_ns if use_stamps else state.log_ns
        order = np.argsort(state_ns, kind="stable")
        rows = np.searchsorted(state_ns[order], action_ns, side="right") - 1
        n_early = int((rows < 0).sum())
        if n_early:
            warnings.append(
                f"{rel}: {n_early} action step(s) precede the first state message; they use it"
            )
        state_values = state.values[order][np.maximum(rows, 0)]
    elif state is not None:
        state_values = state.values
    return _Episode(
        action=action.values,
        state=state_values,
        timestamp_s=(action_ns - action_ns[0]).astype(np.float64) / 1e9,
        action_names=action.names,
        state_names=() if state is None else state.names,
        fps_hz=fps_hz,
        profile=profile,
        warnings=tuple(warnings),
    )


def _check_width(episodes: list[_Episode], episode: _Episode, rel: str, *, rel_first: str) -> None:
    if episodes and episode.action.shape[1] != episodes[0].action.shape[1]:
        raise SchemaError(
            f"expected {episodes[0].action.shape[1]} action values per step (as in {rel_first}); "
            f"found {episode.action.shape[1]} in {rel}"
        )


def _assemble(episodes: list[_Episode], root: Path) -> EpisodeBatch:
    first = episodes[0]
    warnings = [w for e in episodes for w in e.warnings]
    has_state = all(e.state is not None for e in episodes)
    if has_state and len({e.state.shape[1] for e in episodes}) > 1:
        widths = sorted({e.state.shape[1] for e in episodes})
        warnings.append(f"state dropped: files have different state widths {widths}")
        has_state = False
    declared = sorted({e.fps_hz for e in episodes if e.fps_hz is not None})
    if len(declared) > 1:
        warnings.append(f"files declare different frame rates {declared} Hz; using {declared[0]}")
    profiles = sorted({e.profile for e in episodes if e.profile})
    return EpisodeBatch(
        action=np.concatenate([e.action for e in episodes]),
        state=np.concatenate([e.state for e in episodes]) if has_state else None,
        timestamp_s=np.concatenate([e.timestamp_s for e in episodes]),
        offsets=offsets_from_lengths([e.action.shape[0] for e in episodes]),
        episode_index=np.arange(len(episodes), dtype=np.int64),
        fps_hz=declared[0] if declared else None,
        timestamps_synthesized=False,
        action_names=first.action_names,
        state_names=first.state_names if has_state else (),
        source=DatasetSource("mcap", str(root), "+".join(profiles) or None),
        warnings=tuple(warnings),
    )
