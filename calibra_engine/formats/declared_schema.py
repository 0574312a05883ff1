"""What LeRobot's ``meta/info.json`` declares about the data versus what the files hold.

The files are the truth (docs/DESIGN.md §3), so a declared feature shape, dtype or frame rate
that disagrees with them never changes how the data is read; it becomes a dataset warning
(``batch.warnings``, shown in the report and the terminal) so that a wrong ``info.json``, which
LeRobot's own loaders and training scripts do trust, is not audited silently.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from calibra_engine.batch import EpisodeBatch

__all__ = [
    "FPS_RELATIVE_TOLERANCE",
    "declared_schema_warnings",
    "source_schema_warnings",
    "with_declared_schema_warnings",
]

# A declared rate is nominal: the median recorded step of a healthy clock stays within 1% of it
# (NTSC 29.97 vs 30 Hz is 0.1%); a wrong declaration is off by whole factors (15 vs 30 Hz).
FPS_RELATIVE_TOLERANCE = 0.01


def _stored_dtype(file: Path, key: str) -> np.dtype | None:
    """Element dtype of column ``key`` in the parquet footer of ``file`` (None if unknown)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        kind = pq.read_schema(file).field(key).type
    except (pa.ArrowException, OSError, KeyError):
        return None
    while hasattr(kind, "value_type"):  # list / fixed-size list / large list
        kind = kind.value_type
    try:
        return np.dtype(kind.to_pandas_dtype())
    except (NotImplementedError, TypeError):
        return None


def _feature_warnings(
    features: dict[str, Any], key: str, width: int, stored: np.dtype | None
) -> list[str]:
    declared = features.get(key)
    if not isinstance(declared, dict):
        if not features:
            return []  # no declarations at all: nothing to disagree with
        return [f"info.json declares no feature '{key}'; the data has {width} values per step"]
    out = []
    shape = declared.get("shape")
    valid_shape = isinstance(shape, list) and all(isinstance(s, int) for s in shape)
    if valid_shape and math.prod(shape) != width:
        out.append(
            f"info.json declares features['{key}'] shape {shape}; the data has {width} "
            "values per step (using the data)"
        )
    dtype = declared.get("dtype")
    if dtype is not None and stored is not None:
        try:
            matches = np.dtype(str(dtype)) == stored
        except TypeError:
            matches = False
        if not matches:
            out.append(
                f"info.json declares features['{key}'] dtype '{dtype}'; the data stores "
                f"{stored.name} (using the data)"
            )
    return out


def _fps_warnings(batch: EpisodeBatch) -> list[str]:
    if batch.fps_hz is None or batch.timestamps_synthesized or batch.n_steps < 2:
        return []
    step_s = np.diff(batch.timestamp_s)
    within = np.ones(step_s.size, bool)
    within[batch.offsets[1:-1] - 1] = False  # no step across an episode boundary
    step_s = step_s[within & np.isfinite(step_s) & (step_s > 0)]
    if not step_s.size:
        return []
    measured_hz = 1.0 / float(np.median(step_s))
    if abs(measured_hz - batch.fps_hz) <= FPS_RELATIVE_TOLERANCE * batch.fps_hz:
        return []
    return [
        f"info.json declares fps {batch.fps_hz:g}; the timestamps step at a median "
        f"{1.0 / measured_hz:.4g} s ({measured_hz:.4g} Hz){_unit_hint(measured_hz, batch.fps_hz)}"
    ]


_TIME_UNITS = {1e3: "milliseconds", 1e6: "microseconds", 1e9: "nanoseconds"}


def _unit_hint(measured_hz: float, declared_hz: float) -> str:
    """``: timestamps in milliseconds?`` when the two rates differ by a time unit's factor.

    LeRobot timestamps are seconds; a converter that wrote ms, µs or ns makes every step a
    gap of 1,000x the declared interval (every episode then reads as dropping frames).
    """
    for factor, unit in _TIME_UNITS.items():
        if abs(declared_hz / measured_hz - factor) <= FPS_RELATIVE_TOLERANCE * factor:
            return f": timestamps in {unit}? LeRobot stores seconds (each step reads as a gap)"
    return ""


def declared_schema_warnings(
    batch: EpisodeBatch, info: dict[str, Any], action_key: str, state_key: str | None, file: Path
) -> list[str]:
    """Disagreements between ``info.json`` and the loaded data, as warning messages.

    Parameters
    ----------
    batch : EpisodeBatch
        The data as loaded (widths, timestamps, declared ``fps_hz``).
    info : dict
        Parsed ``meta/info.json``.
    action_key, state_key : str, str or None
        The columns read as action and state.
    file : Path
        A data file whose parquet footer gives the stored dtypes.

    Returns
    -------
    list of str
        One message per declared shape, dtype or fps that disagrees with the data.
    """
    features = info.get("features") if isinstance(info.get("features"), dict) else {}
    out = _feature_warnings(
        features, action_key, int(batch.action.shape[1]), _stored_dtype(file, action_key)
    )
    if state_key is not None and batch.state is not None:
        out += _feature_warnings(
            features, state_key, int(batch.state.shape[1]), _stored_dtype(file, state_key)
        )
    return out + _fps_warnings(batch)


def with_declared_schema_warnings(
    batch: EpisodeBatch, info: dict[str, Any], keys: Any, file: Path
) -> EpisodeBatch:
    """``batch`` with :func:`declared_schema_warnings` appended (``keys``: the loader's Keys)."""
    found = declared_schema_warnings(batch, info, keys.action, keys.state, file)
    return batch.with_warnings(*found) if found else batch


def source_schema_warnings(source: Any, sample: EpisodeBatch) -> list[str]:
    """:func:`declared_schema_warnings` of a streamed LeRobot source, judged on its sample.

    ``source`` is a chunked reader with ``root``, ``files``, ``keys`` and ``info`` (the
    LeRobot one); any other source declares nothing and gets no warning. With every episode
    in the sample the messages equal those of the in-memory loader.
    """
    info, keys, files = (getattr(source, name, None) for name in ("info", "keys", "files"))
    if not isinstance(info, dict) or keys is None or not files:
        return []
    first = Path(source.root) / files[0]
    return declared_schema_warnings(sample, info, keys.action, keys.state, first)
