"""RLDS adapter: TFDS TFRecord shards of ``tf.train.Example`` episodes, read without TensorFlow.

Each record is one episode whose step features are flattened under ``steps/...`` (one
value list holding every step), episode features under ``episode_metadata/...``. Shapes
per step come from ``features.json``; see ``docs/formats-rlds.md`` for the layout and the
mapping onto :class:`~calibra_engine.batch.EpisodeBatch`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import DatasetSource, EpisodeBatch, offsets_from_lengths
from calibra_engine.errors import DatasetError, FormatNotRecognizedError
from calibra_engine.formats._rlds_record import (
    TIMESTAMP_KEYS,
    Columns,
    Episodes,
    Where,
    read_record,
    resolve_columns,
)
from calibra_engine.formats._tf_example import WireFormatError, parse_record
from calibra_engine.formats._tfds_metadata import (
    FeatureSpec,
    declared_control_frequency_hz,
    declared_shard_lengths,
    find_data_dir,
    flatten_features,
    is_shard_name,
    read_json,
    sort_shards,
)
from calibra_engine.formats._tfrecord import split_records
from calibra_engine.formats.paths import relative_name, require_exists

__all__ = ["DEFAULT_CONTROL_FREQUENCY_HZ", "is_rlds", "load_rlds"]

DEFAULT_CONTROL_FREQUENCY_HZ = 10.0
"""Step rate assumed when a dataset has neither timestamps nor a declared frequency.

A project default, not a TFDS/RLDS field (neither format declares a step rate); the
batch's ``warnings`` record the assumption and ``timestamps_synthesized`` is set.
"""


def is_rlds(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an RLDS/TFDS dataset directory.

    True when ``path`` (or one directory below it, e.g. a version dir ``1.0.0/``) holds
    ``*.tfrecord*`` shards next to ``dataset_info.json`` and/or ``features.json``.
    Opens no shard.
    """
    data_dir, _ = find_data_dir(Path(path))
    return data_dir is not None


@dataclass
class _Reader:
    """Reads shards record by record into :class:`Episodes`."""

    root: Path
    specs: dict[str, FeatureSpec]
    action_key: str | None
    state_key: str | None
    verify_crc: bool
    columns: Columns | None = None
    episodes: Episodes = field(default_factory=Episodes)

    def read_shard(self, shard: Path) -> int:
        """Append every record of ``shard``; returns its number of records."""
        name = relative_name(shard, self.root)
        try:
            buffer = shard.read_bytes()
        except OSError as err:
            raise DatasetError(
                f"cannot read TFRecord shard {name}: {err.strerror}", path=shard
            ) from err
        spans = split_records(buffer, name=name, path=shard, verify_crc=self.verify_crc)
        for record, (start, length) in enumerate(
            zip(spans.starts.tolist(), spans.lengths.tolist(), strict=True)
        ):
            where = Where(name, record, shard)
            buf = buffer[start : start + length]
            try:
                features, is_sequence = parse_record(buf)
            except WireFormatError as err:
                raise DatasetError(
                    f"expected a serialized tf.train.Example in {where}; cannot decode it: {err}",
                    path=shard,
                ) from err
            if self.columns is None:
                self.columns = resolve_columns(
                    self.action_key, self.state_key, features, self.specs, where
                )
            read_record(
                buf,
                where=where,
                columns=self.columns,
                specs=self.specs,
                features=features,
                is_sequence=is_sequence,
                episodes=self.episodes,
            )
        return spans.n_records


def _not_recognized(root: Path) -> FormatNotRecognizedError:
    try:
        found = sorted(p.name + ("/" if p.is_dir() else "") for p in root.iterdir())
    except OSError:
        found = []
    shown = ", ".join(found[:20]) + (f", ... ({len(found)} entries)" if len(found) > 20 else "")
    nested = [name for name in found[:20] if name.endswith("/") and is_rlds(root / name)]
    hint = f"; {nested[0]} is an RLDS dataset: pass {root / nested[0]}" if nested else ""
    return FormatNotRecognizedError(
        f"expected an RLDS/TFDS dataset: *.tfrecord* shards next to dataset_info.json or "
        f"features.json in {root} or one directory below it; found: {shown or 'nothing'}{hint}",
        path=root,
    )


def _locate(root: Path) -> tuple[Path, list[Path], list[str]]:
    """Directory with the metadata, its shards, and warnings.

    Accepts what :func:`is_rlds` accepts, plus (as ``detect_format`` routes them here) a
    single shard file or a directory of shards without metadata.
    """
    if root.is_file():
        if not is_shard_name(root.name):
            raise _not_recognized(root.parent)
        return root.parent, [root], []
    data_dir, warnings = find_data_dir(root)
    if data_dir is None:
        data_dir = root
    shards = [p for p in data_dir.iterdir() if p.is_file() and is_shard_name(p.name)]
    if not shards:
        raise _not_recognized(root)
    return data_dir, shards, warnings


def _count_warnings(info: dict | None, shards: list[Path], n_records: list[int]) -> list[str]:
    declared = declared_shard_lengths(info)
    if not declared:
        return []
    total_declared = sum(sum(v) for v in declared.values())
    if total_declared == sum(n_records):
        return []
    splits = ", ".join(f"{k}: {sum(v)}" for k, v in declared.items())
    return [
        f"dataset_info.json declares {total_declared} episodes (shardLengths, {splits}); "
        f"{sum(n_records)} records found in {len(shards)} shards; using the records"
    ]


def _timestamps(
    episodes: Episodes, lengths: NDArray[np.int64], info: dict | None
) -> tuple[NDArray[np.float64], float | None, bool, list[str]]:
    """Per-step timestamps, declared frequency, whether synthesized, and warnings."""
    fps_hz = declared_control_frequency_hz(info)
    if episodes.timestamp_s:
        return np.concatenate(episodes.timestamp_s), fps_hz, False, []
    rate_hz = fps_hz or DEFAULT_CONTROL_FREQUENCY_HZ
    origin = "declared in dataset_info.json" if fps_hz else "default; none declared"
    step = np.arange(int(lengths.sum()), dtype=np.int64) - np.repeat(
        offsets_from_lengths(lengths)[:-1], lengths
    )
    warning = (
        f"no per-step timestamps ({' or '.join(TIMESTAMP_KEYS)}); synthesized at "
        f"{rate_hz:g} Hz ({origin})"
    )
    return step / rate_hz, fps_hz, True, [warning]


def load_rlds(
    path: str | os.PathLike[str],
    *,
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    verify_crc: bool = True,
) -> EpisodeBatch:
    """Load an RLDS (TFDS TFRecord) dataset into an :class:`EpisodeBatch`, without TensorFlow.

    Parameters
    ----------
    path : path-like
        Dataset directory (``NAME/`` or its version dir ``NAME/1.0.0/``).
    action_key : str, optional
        Step feature used as ``action`` (``steps/`` prefix optional). Default
        ``steps/action``; a dict action (``steps/action/*``) is concatenated in
        features.json order.
    state_key : str, optional
        Step feature used as ``state``. Default: ``steps/observation/state``, else the
        first numeric ``steps/observation/*state*`` key (sorted); None when there is none.
    progress : callable(n_shards_done, n_shards), optional
        Called after each shard.
    verify_crc : bool, default=True
        Check the masked CRC32C of every record (vectorized, ~100 MB/s).

    Returns
    -------
    EpisodeBatch
        ``action`` (n_steps, d) float32; ``timestamp_s`` from
        ``steps/observation/timestamp`` or ``steps/timestamp`` (seconds), else synthesized
        at the declared control frequency or 10 Hz (``timestamps_synthesized=True``, with a
        warning). ``episode_index`` numbers episodes 0.. in shard order.

    Raises
    ------
    FormatNotRecognizedError
        No shards with TFDS metadata at ``path`` (the message lists what is there).
    DatasetError
        A shard is truncated, fails its CRC, or holds a record that is not an Example.
    SchemaError
        The action/state key is missing (the message lists the keys found), or a feature
        has a different number of values per step than features.json declares.
    """
    root = require_exists(path)
    data_dir, shards, warnings = _locate(root)
    info = read_json(data_dir / "dataset_info.json", root=root)
    features_path = data_dir / "features.json"
    specs = flatten_features(
        read_json(features_path, root=root), name=relative_name(features_path, root)
    )
    if not specs:
        warnings.append("no features.json; per-step shapes inferred as n_values / n_steps")
    shards = sort_shards(shards, info)
    reader = _Reader(root, specs, action_key, state_key, verify_crc)
    n_records = []
    for done, shard in enumerate(shards, start=1):
        n_records.append(reader.read_shard(shard))
        if progress is not None:
            progress(done, len(shards))
    episodes = reader.episodes
    if not episodes.lengths:
        raise DatasetError(
            f"expected at least one non-empty episode in {len(shards)} shards under "
            f"{relative_name(data_dir, root)}; found {sum(n_records)} records with 0 steps",
            path=root,
        )
    lengths = np.asarray(episodes.lengths, dtype=np.int64)
    timestamp_s, fps_hz, synthesized, time_warnings = _timestamps(episodes, lengths, info)
    return EpisodeBatch(
        action=np.concatenate(episodes.action),
        state=np.concatenate(episodes.state) if episodes.state else None,
        timestamp_s=timestamp_s,
        offsets=offsets_from_lengths(lengths),
        episode_index=np.arange(lengths.size, dtype=np.int64),
        fps_hz=fps_hz,
        timestamps_synthesized=synthesized,
        action_names=reader.columns.action_names if reader.columns else (),
        source=DatasetSource("rlds", str(path), None if info is None else info.get("version")),
        warnings=(
            *warnings,
            *_count_warnings(info, shards, n_records),
            *episodes.warnings,
            *time_warnings,
        ),
    )
