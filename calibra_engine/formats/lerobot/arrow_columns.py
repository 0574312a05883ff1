"""Arrow columns to numpy arrays, and the row-level pieces shared by the LeRobot readers.

Used by :mod:`calibra_engine.formats.lerobot.read`, :mod:`calibra_engine.formats.lerobot.chunks`
and :mod:`calibra_engine.formats.lerobot.incremental`; nothing here knows the LeRobot file layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import gripper_dims
from calibra_engine.errors import DatasetError, SchemaError
from calibra_engine.formats.paths import relative_name

__all__ = [
    "Columns",
    "Keys",
    "Part",
    "column_matrix",
    "column_vector",
    "concat_parts",
    "gripper_extras",
    "row_order",
    "schema_names",
    "step_timestamps",
]


@dataclass(frozen=True)
class Keys:
    """Column names to read: action, state (or None) and those optional columns present."""

    action: str
    state: str | None
    optional: tuple[str, ...]  # of timestamp, frame_index, episode_index, task_index


@dataclass(frozen=True)
class Part:
    """Columns of one data file as numpy arrays (``where`` names it, relative to the root)."""

    n_rows: int
    where: str
    action: NDArray
    state: NDArray | None
    vectors: dict[str, NDArray]


def schema_names(file: Path, root: Path) -> list[str]:
    """Column names of a parquet file (only its footer is read)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return list(pq.read_schema(file).names)
    except (pa.ArrowException, OSError) as err:
        raise DatasetError(
            f"cannot read {relative_name(file, root)} as parquet: {err}", path=file
        ) from err


_NUMPY_DTYPES = {
    name: np.dtype(dtype)
    for name, dtype in (
        ("halffloat", np.float16),
        ("float", np.float32),
        ("double", np.float64),
        *(
            (f"{sign}int{bits}", f"{sign}int{bits}")
            for sign in ("", "u")
            for bits in (8, 16, 32, 64)
        ),
    )
}


def _arrow_to_numpy(values: Any) -> NDArray:
    """Zero-copy, read-only ndarray view of a null-free numeric Arrow array.

    ``pyarrow.Array.to_numpy`` imports pandas (~0.3 s) even for a zero-copy view, so
    fixed-width numbers are viewed through their data buffer; anything else (booleans,
    nulls) goes through ``to_numpy``.
    """
    dtype = _NUMPY_DTYPES.get(str(values.type))
    if dtype is None or values.null_count:
        return values.to_numpy(zero_copy_only=False)
    data = values.buffers()[1]
    if data is None:
        return np.empty(0, dtype=dtype)
    view = np.frombuffer(
        data, dtype=dtype, count=len(values), offset=values.offset * dtype.itemsize
    )
    view.flags.writeable = False
    return view


def column_matrix(column: Any, *, key: str, where: str, episodes: NDArray | None = None) -> NDArray:
    """(n_rows, width) ndarray from a list, fixed-size-list or scalar Arrow column."""
    import pyarrow as pa

    array = column.combine_chunks()
    n_rows = len(array)
    kind = array.type
    if array.null_count:
        row = int(np.flatnonzero(array.is_null().to_numpy(zero_copy_only=False))[0])
        raise SchemaError(f"column '{key}' is null at row {row} of {where}; expected a value")
    # child values sliced by hand: Array.flatten / value_lengths import pyarrow.compute
    if pa.types.is_fixed_size_list(kind):
        width = kind.list_size
        values = array.values.slice(array.offset * width, n_rows * width)
    elif pa.types.is_list(kind) or pa.types.is_large_list(kind):
        offsets = _arrow_to_numpy(array.offsets)
        lengths = np.diff(offsets)
        width = int(lengths[0]) if n_rows else 0
        bad = np.flatnonzero(lengths != width)
        if bad.size:
            row = int(bad[0])
            episode = "" if episodes is None else f" (episode {int(episodes[row])})"
            raise SchemaError(
                f"column '{key}' must have the same width on every row; row 0 of {where} has "
                f"{width} values, row {row}{episode} has {int(lengths[row])}"
            )
        values = array.values.slice(int(offsets[0]), int(offsets[-1] - offsets[0]))
    else:
        width, values = 1, array
    value_type = values.type
    if not (
        pa.types.is_floating(value_type)
        or pa.types.is_integer(value_type)
        or pa.types.is_boolean(value_type)
    ):
        raise SchemaError(
            f"column '{key}' in {where} has type {kind}; expected numbers or lists of numbers"
        )
    return _arrow_to_numpy(values).reshape(n_rows, width)


def column_vector(column: Any, *, key: str, where: str) -> NDArray:
    """(n_rows,) ndarray from a scalar (or width-1 list) Arrow column."""
    matrix = column_matrix(column, key=key, where=where)
    if matrix.shape[1] != 1:
        raise SchemaError(
            f"column '{key}' in {where} must hold one value per step; found {matrix.shape[1]}"
        )
    return matrix[:, 0]


@dataclass(frozen=True)
class Columns:
    """Columns of several parts, concatenated in reading order."""

    n_rows: int
    action: NDArray
    state: NDArray | None
    vectors: dict[str, NDArray]


def _check_width(parts: list[Part], key: str, attribute: str) -> None:
    first = parts[0]
    width = getattr(first, attribute).shape[1]
    for part in parts[1:]:
        found = getattr(part, attribute).shape[1]
        if found != width:
            episode = int(part.vectors["episode_index"][0])
            raise SchemaError(
                f"expected column '{key}' with {width} values per step (as in {first.where}); "
                f"found {found} in {part.where} (episode {episode})"
            )


def concat_parts(parts: list[Part], keys: Keys) -> Columns:
    """Concatenate parts; raises SchemaError where action/state widths differ."""
    if not parts:
        return Columns(0, np.zeros((0, 0), np.float32), None, {})
    _check_width(parts, keys.action, "action")
    if len(parts) == 1:  # one data file: its arrays as they are, no copy
        only = parts[0]
        return Columns(only.n_rows, only.action, only.state if keys.state else None, only.vectors)
    state = None
    if keys.state:
        _check_width(parts, keys.state, "state")
        state = np.concatenate([p.state for p in parts])
    vectors = {k: np.concatenate([p.vectors[k] for p in parts]) for k in parts[0].vectors}
    return Columns(
        sum(p.n_rows for p in parts), np.concatenate([p.action for p in parts]), state, vectors
    )


def row_order(episodes: NDArray, frames: NDArray | None) -> NDArray | None:
    """Stable (episode_index, frame_index) order, or None when rows are already in it."""
    step = np.diff(episodes)
    in_order = bool((step >= 0).all())
    if in_order and frames is not None:
        in_order = bool((np.diff(frames)[step == 0] >= 0).all())
    if in_order:
        return None
    if frames is None:
        return np.argsort(episodes, kind="stable")
    return np.lexsort((frames, episodes))


def step_timestamps(
    vectors: dict[str, NDArray], offsets: NDArray[np.int64], fps_hz: float | None
) -> tuple[NDArray[np.float64], bool]:
    """(n_steps,) seconds and whether they were synthesized from ``frame_index / fps_hz``."""
    if "timestamp" in vectors:
        return vectors["timestamp"].astype(np.float64), False
    if fps_hz is None:
        raise SchemaError(
            "cannot build timestamps: the data files have no 'timestamp' column and "
            "meta/info.json declares no fps"
        )
    lengths = np.diff(offsets)
    frames = vectors.get("frame_index")
    if frames is None:
        frames = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lengths)
    return frames.astype(np.float64) / fps_hz, True


def gripper_extras(
    action: NDArray,
    action_names: tuple[str, ...],
    state: NDArray | None,
    state_names: tuple[str, ...],
) -> dict[str, NDArray]:
    """``{"gripper": (n_steps, 1)}`` from the first action (else state) dim named *gripper*."""
    for values, names in ((action, action_names), (state, state_names)):
        hits = gripper_dims(names)
        if values is not None and hits:
            return {"gripper": values[:, hits[0] : hits[0] + 1]}
    return {}
