"""One RLDS record -> episodes: resolve the step keys, decode, reshape per step, split.

The record is a ``tf.train.Example`` whose step features hold every step flattened
(``steps/action`` = n_steps x 7 floats); ``features.json`` gives the per-step shape.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import SchemaError
from calibra_engine.formats._tf_example import (
    BYTES,
    FLOAT,
    INT64,
    KIND_NAMES,
    RawFeature,
    decode_floats,
    decode_int64s,
)
from calibra_engine.formats._tfds_metadata import FeatureSpec

__all__ = ["TIMESTAMP_KEYS", "Columns", "Episodes", "Where", "read_record", "resolve_columns"]

_STEP_COUNT_KEYS = ("steps/is_first", "steps/is_last", "steps/is_terminal")
TIMESTAMP_KEYS = ("steps/observation/timestamp", "steps/timestamp")


@dataclass(frozen=True)
class Where:
    """A record of a shard, for messages: ``NAME-train.tfrecord-00000-of-00002 record 3``."""

    shard: str
    record: int
    path: Path

    def __str__(self) -> str:
        return f"{self.shard} record {self.record}"


@dataclass
class Columns:
    """Which record keys feed which batch column (resolved on the first record)."""

    action: tuple[str, ...]
    state: str | None
    timestamp: str | None
    action_names: tuple[str, ...] = ()


@dataclass
class Episodes:
    """Per-episode arrays gathered while reading; concatenated once at the end."""

    action: list[NDArray[np.float32]] = field(default_factory=list)
    state: list[NDArray[np.float32]] = field(default_factory=list)
    timestamp_s: list[NDArray[np.float64]] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _numeric(buf: bytes, feature: RawFeature, key: str, where: Where) -> NDArray:
    if feature.kind == FLOAT:
        return decode_floats(buf, feature)
    if feature.kind == INT64:
        return decode_int64s(buf, feature)
    if feature.kind == 0:
        return np.zeros(0, dtype=np.float32)
    raise SchemaError(
        f"expected '{key}' to be a float_list or int64_list; found {KIND_NAMES[feature.kind]} "
        f"in {where} (encoded tensors and images are not decoded)",
        path=where.path,
    )


def _per_step(
    values: NDArray, n_steps: int, key: str, spec: FeatureSpec | None, where: Where
) -> NDArray:
    """Reshape a flattened step feature to (n_steps, values_per_step), checking features.json."""
    declared = None if spec is None else spec.values_per_step
    if declared is not None and values.size != n_steps * declared:
        per_step = f"{values.size / n_steps:g}" if n_steps else "?"
        raise SchemaError(
            f"features.json declares '{key}' with shape {list(spec.shape)} ({declared} values "
            f"per step); found {values.size} values for {n_steps} steps ({per_step} per step) "
            f"in {where}",
            path=where.path,
        )
    if n_steps == 0 or values.size % n_steps:
        raise SchemaError(
            f"expected '{key}' to hold a whole number of values per step; found {values.size} "
            f"values for {n_steps} steps in {where}",
            path=where.path,
        )
    return values.reshape(n_steps, values.size // n_steps)


def _candidates(requested: str) -> tuple[str, ...]:
    return (requested,) if requested.startswith("steps/") else (requested, f"steps/{requested}")


def _keys_message(features: dict[str, RawFeature]) -> str:
    return ", ".join(f"{k} ({KIND_NAMES[f.kind]})" for k, f in sorted(features.items()))


def _resolve_action(
    requested: str | None,
    features: dict[str, RawFeature],
    specs: dict[str, FeatureSpec],
    where: Where,
) -> tuple[str, ...]:
    """Keys to concatenate into ``action`` (one key, or the children of a dict action)."""
    for key in _candidates(requested or "steps/action"):
        if key in features:
            return (key,)
        children = [k for k in features if k.startswith(f"{key}/") and features[k].kind != BYTES]
        if children:  # a dict action (e.g. world_vector + rotation_delta + gripper)
            order = {k: i for i, k in enumerate(specs)}
            children.sort(key=lambda k: (order.get(k, len(order)), k))
            return tuple(children)
    raise SchemaError(
        f"expected action key '{requested or 'steps/action'}' in {where}; found keys: "
        f"{_keys_message(features)}; pass action_key= one of the steps/... numeric keys",
        path=where.path,
    )


def _resolve_state(
    requested: str | None, features: dict[str, RawFeature], where: Where
) -> str | None:
    if requested is not None:
        for key in _candidates(requested):
            if key in features:
                return key
        raise SchemaError(
            f"expected state key '{requested}' in {where}; found keys: {_keys_message(features)}",
            path=where.path,
        )
    numeric = sorted(k for k, f in features.items() if f.kind in (FLOAT, INT64))
    if "steps/observation/state" in numeric:
        return "steps/observation/state"
    prefix = "steps/observation/"
    matches = [k for k in numeric if k.startswith(prefix) and "state" in k[len(prefix) :]]
    return matches[0] if matches else None


def resolve_columns(
    action_key: str | None,
    state_key: str | None,
    features: dict[str, RawFeature],
    specs: dict[str, FeatureSpec],
    where: Where,
) -> Columns:
    action = _resolve_action(action_key, features, specs, where)
    timestamp = next((k for k in TIMESTAMP_KEYS if k in features), None)
    return Columns(action, _resolve_state(state_key, features, where), timestamp)


def _require(features: dict[str, RawFeature], key: str, where: Where) -> RawFeature:
    if key not in features:
        raise SchemaError(
            f"expected key '{key}' (present in the first record) in {where}; found keys: "
            f"{_keys_message(features)}",
            path=where.path,
        )
    return features[key]


def _count_steps(
    buf: bytes, features: dict[str, RawFeature], columns: Columns, is_sequence: bool
) -> tuple[int, NDArray[np.bool_] | None, NDArray[np.bool_] | None]:
    """Steps in the record and its ``is_first`` / ``is_last`` flags (None when absent)."""
    flags = {}
    for key in _STEP_COUNT_KEYS[:2]:
        if key in features and features[key].kind == INT64:
            flags[key] = decode_int64s(buf, features[key]).astype(bool)
    is_first, is_last = flags.get("steps/is_first"), flags.get("steps/is_last")
    if is_sequence:
        return len(features[columns.action[0]].spans), is_first, is_last
    for key in _STEP_COUNT_KEYS:
        if key in flags:
            return flags[key].size, is_first, is_last
        if key in features and features[key].kind == INT64:
            return decode_int64s(buf, features[key]).size, is_first, is_last
    return -1, is_first, is_last


def _part_names(keys: tuple[str, ...], parts: list[NDArray]) -> tuple[str, ...]:
    """Dimension names of a concatenated dict action: ``world_vector_0`` ... ``gripper``."""
    names = []
    for key, part in zip(keys, parts, strict=True):
        leaf = key.rsplit("/", 1)[-1]
        width = part.shape[1]
        names.extend([leaf] if width == 1 else [f"{leaf}_{i}" for i in range(width)])
    return tuple(names)


def _check_width(previous: list[NDArray], values: NDArray, key: str, where: Where) -> None:
    if previous and previous[0].shape[1] != values.shape[1]:
        raise SchemaError(
            f"expected '{key}' with {previous[0].shape[1]} values per step (as in the first "
            f"record); found {values.shape[1]} in {where}",
            path=where.path,
        )


def _episode_starts(
    n_steps: int, is_first: NDArray[np.bool_] | None, is_last: NDArray[np.bool_] | None
) -> NDArray[np.int64]:
    """Start rows of the episodes inside one record, from is_first and is_last."""
    marks = np.zeros(n_steps + 1, dtype=bool)
    marks[0] = True
    if is_first is not None and is_first.size == n_steps:
        marks[:n_steps] |= is_first
    if is_last is not None and is_last.size == n_steps:
        marks[1 : n_steps + 1] |= is_last
    marks[n_steps] = False
    return np.flatnonzero(marks)


def read_record(
    buf: bytes,
    *,
    where: Where,
    columns: Columns,
    specs: dict[str, FeatureSpec],
    features: dict[str, RawFeature],
    is_sequence: bool,
    episodes: Episodes,
) -> None:
    """Append the episode(s) of one parsed record."""
    n_steps, is_first, is_last = _count_steps(buf, features, columns, is_sequence)
    raw = {key: _numeric(buf, _require(features, key, where), key, where) for key in columns.action}
    if n_steps < 0:
        spec = specs.get(columns.action[0])
        declared = None if spec is None else spec.values_per_step
        if declared is None or len(columns.action) > 1:
            raise SchemaError(
                f"cannot tell the number of steps in {where}: no {' / '.join(_STEP_COUNT_KEYS)} "
                f"and no declared shape for '{columns.action[0]}' in features.json",
                path=where.path,
            )
        n_steps = raw[columns.action[0]].size // max(declared, 1)
    if n_steps == 0:
        episodes.warnings.append(f"{where} has 0 steps; skipped")
        return
    parts = [_per_step(values, n_steps, k, specs.get(k), where) for k, values in raw.items()]
    action = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
    if len(parts) > 1 and not columns.action_names:
        columns.action_names = _part_names(columns.action, parts)
    _check_width(episodes.action, action, " + ".join(columns.action), where)
    state = None
    if columns.state is not None:
        values = _numeric(buf, _require(features, columns.state, where), columns.state, where)
        state = _per_step(values, n_steps, columns.state, specs.get(columns.state), where)
        _check_width(episodes.state, state, columns.state, where)
    timestamp_s = None
    if columns.timestamp is not None:
        feature = _require(features, columns.timestamp, where)
        values = _numeric(buf, feature, columns.timestamp, where)
        timestamp_s = _per_step(values, n_steps, columns.timestamp, None, where)[:, 0]
    starts = _episode_starts(n_steps, is_first, is_last)
    if starts.size > 1:
        episodes.warnings.append(
            f"{where} holds {starts.size} episodes (is_first/is_last); split into episodes"
        )
    bounds = np.append(starts, n_steps).tolist()
    for begin, end in itertools.pairwise(bounds):
        episodes.action.append(action[begin:end].astype(np.float32, copy=False))
        if state is not None:
            episodes.state.append(state[begin:end].astype(np.float32, copy=False))
        if timestamp_s is not None:
            episodes.timestamp_s.append(timestamp_s[begin:end].astype(np.float64))
        episodes.lengths.append(end - begin)
