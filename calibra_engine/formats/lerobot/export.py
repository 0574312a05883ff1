"""Filtered copies of LeRobot v2.1 and v3.0 datasets: kept episodes renumbered 0..k-1.

Data parquet files are rewritten with every source column (``episode_index`` and ``index``
renumbered, everything else as stored); ``meta/`` is made consistent (info totals and
splits, episode index, per-episode stats of the renumbered columns, dataset stats
recomputed from the kept rows); video files of kept episodes are copied when present.
Shares the v3.0 layout and index columns with :mod:`calibra_engine.formats.lerobot.write`.
Callers write into an empty staging directory (see :mod:`calibra_engine.coreset.export`).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import DatasetError
from calibra_engine.formats.lerobot.write import (
    V3_DATA_PATH,
    V3_EPISODES_FILE,
    episode_index_columns,
    write_json,
)

__all__ = ["export_lerobot_v2", "export_lerobot_v3", "recomputed_stats"]

V2_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V2_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
_EPISODE_FILE = re.compile(r"episode_(\d+)\.parquet")
_QUANTILE = re.compile(r"q(\d\d)")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise DatasetError(f"cannot read {path.name}: {err}", path=path) from err


def _column_matrix(column: Any) -> NDArray[np.float64] | None:
    """A numeric Arrow column as (n_rows, d) float64; None for non-numeric columns."""
    import pyarrow as pa
    import pyarrow.compute as pc

    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    kind = column.type
    n = len(column)
    if pa.types.is_fixed_size_list(kind) or pa.types.is_list(kind):
        if not (pa.types.is_integer(kind.value_type) or pa.types.is_floating(kind.value_type)):
            return None
        flat = pc.list_flatten(column).to_numpy(zero_copy_only=False).astype(np.float64)
        return flat.reshape(n, -1) if n else flat.reshape(0, 1)
    if pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind):
        return column.to_numpy(zero_copy_only=False).astype(np.float64)[:, None]
    return None


def _stat_values(values: NDArray[np.float64], name: str) -> list | None:
    """One LeRobot statistic of (n, d) values, as a list of d numbers."""
    if name == "count":
        return [int(values.shape[0])]
    reducers = {"min": np.min, "max": np.max, "mean": np.mean, "std": np.std}
    if name in reducers:
        return reducers[name](values, axis=0).tolist()
    match = _QUANTILE.fullmatch(name)
    if match:
        return np.quantile(values, int(match.group(1)) / 100.0, axis=0).tolist()
    return None


def recomputed_stats(stats: dict[str, Any], table: Any) -> dict[str, Any]:
    """``stats`` (LeRobot ``{feature: {min, max, mean, std, count, q01...}}``) over ``table``.

    Features that are numeric columns of ``table`` get every statistic recomputed over
    its rows; others (images, videos) keep their source values.
    """
    out = {}
    for feature, entry in stats.items():
        values = None
        if feature in table.column_names and table.num_rows and isinstance(entry, dict):
            values = _column_matrix(table.column(feature))
        if values is None:
            out[feature] = entry
            continue
        out[feature] = {}
        for name, old in entry.items():
            new = _stat_values(values, name)
            out[feature][name] = old if new is None else new
    return out


def _renumbered(table: Any, new_episode: NDArray[np.int64], first_index: int) -> Any:
    """``table`` with ``episode_index`` and ``index`` replaced (types kept)."""
    import pyarrow as pa

    for name, values in (
        ("episode_index", new_episode),
        ("index", np.arange(first_index, first_index + table.num_rows, dtype=np.int64)),
    ):
        if name in table.column_names:
            position = table.column_names.index(name)
            kind = table.schema.field(name).type
            table = table.set_column(position, name, pa.array(values).cast(kind))
    return table


def _video_keys(info: dict[str, Any]) -> list[str]:
    features = info.get("features", {})
    return [k for k, v in features.items() if isinstance(v, dict) and v.get("dtype") == "video"]


def _copy_tree_files(source: Path, staging: Path, names: tuple[str, ...]) -> None:
    """Copy top-level files (README, LICENSE...) and untouched ``meta/`` files."""
    for path in source.iterdir():
        if path.is_file():
            shutil.copy2(path, staging / path.name)
    for name in names:
        path = source / "meta" / name
        if path.is_file():
            (staging / "meta").mkdir(exist_ok=True)
            shutil.copy2(path, staging / "meta" / name)


def _updated_info(info: dict[str, Any], n_episodes: int, n_steps: int) -> dict[str, Any]:
    info = dict(info)
    info["total_episodes"] = n_episodes
    info["total_frames"] = n_steps
    info["splits"] = {"train": f"0:{n_episodes}"}
    return info


def _v2_episode_files(root: Path) -> dict[int, Path]:
    found = {}
    for path in sorted((root / "data").rglob("episode_*.parquet")):
        match = _EPISODE_FILE.fullmatch(path.name)
        if match:
            found[int(match.group(1))] = path
    return found


def _jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def _index_stats(entry: dict, values: NDArray[np.float64]) -> dict:
    return {name: (_stat_values(values, name) or old) for name, old in entry.items()}


def _v2_episode_lines(
    source: Path, staging: Path, mapping: dict[int, int], tables: dict[int, Any]
) -> None:
    """``meta/episodes.jsonl`` and ``meta/episodes_stats.jsonl`` of the kept episodes."""
    for name in ("episodes.jsonl", "episodes_stats.jsonl"):
        lines = [e for e in _jsonl(source / "meta" / name) if e.get("episode_index") in mapping]
        if not lines and not (source / "meta" / name).is_file():
            continue
        lines.sort(key=lambda e: mapping[e["episode_index"]])
        for entry in lines:
            new = mapping[entry["episode_index"]]
            entry["episode_index"] = new
            stats = entry.get("stats", {})
            for column in ("episode_index", "index"):
                if column in stats and column in tables[new].column_names:
                    values = _column_matrix(tables[new].column(column))
                    stats[column] = _index_stats(stats[column], values)
        text = "".join(json.dumps(e) + "\n" for e in lines)
        (staging / "meta").mkdir(exist_ok=True)
        (staging / "meta" / name).write_text(text, encoding="utf-8")


def export_lerobot_v2(source: Path, staging: Path, kept_episode_index: NDArray[np.int64]) -> int:
    """Write the kept episodes of the v2.1 dataset ``source`` into ``staging``.

    Returns the number of video files copied.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = _read_json(source / "meta" / "info.json")
    chunks_size = int(info.get("chunks_size", 1000))
    files = _v2_episode_files(source)
    mapping = {int(e): new for new, e in enumerate(kept_episode_index.tolist())}
    tables, n_steps, n_videos = {}, 0, 0
    video_keys = _video_keys(info)
    for old, new in mapping.items():
        if old not in files:
            raise DatasetError(f"no data file for episode {old} under data/ in {source}")
        table = pq.read_table(files[old])
        table = _renumbered(table, np.full(table.num_rows, new, np.int64), n_steps)
        n_steps += table.num_rows
        tables[new] = table
        fields = {"episode_chunk": new // chunks_size, "episode_index": new}
        target = staging / V2_DATA_PATH.format(**fields)
        target.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, target)
        n_videos += _copy_v2_videos(source, staging, info, video_keys, old, fields)
    _copy_tree_files(source, staging, ("tasks.jsonl",))
    _v2_episode_lines(source, staging, mapping, tables)
    new_info = _updated_info(info, len(mapping), n_steps)
    new_info.update(data_path=V2_DATA_PATH, video_path=V2_VIDEO_PATH if video_keys else None)
    if "total_chunks" in info:
        new_info["total_chunks"] = int(np.ceil(len(mapping) / chunks_size))
    if "total_videos" in info:
        new_info["total_videos"] = len(mapping) * len(video_keys)
    write_json(staging / "meta" / "info.json", new_info)
    if (source / "meta" / "stats.json").is_file():
        stats = _read_json(source / "meta" / "stats.json")
        table = pa.concat_tables(tables.values(), promote_options="permissive")
        write_json(staging / "meta" / "stats.json", recomputed_stats(stats, table))
    return n_videos


def _copy_v2_videos(
    source: Path, staging: Path, info: dict, keys: list[str], old: int, fields: dict
) -> int:
    template = info.get("video_path") or V2_VIDEO_PATH
    chunks_size = int(info.get("chunks_size", 1000))
    n_copied = 0
    for key in keys:
        chunk = old // chunks_size
        path = source / template.format(
            episode_chunk=chunk, chunk_index=chunk, video_key=key, episode_index=old
        )
        if path.is_file():
            target = staging / V2_VIDEO_PATH.format(video_key=key, **fields)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)
            n_copied += 1
    return n_copied


def _read_all(files: list[Path]) -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa.concat_tables([pq.read_table(f) for f in files], promote_options="permissive")


def _kept_rows(table: Any, mapping: dict[int, int]) -> tuple[Any, NDArray[np.int64]]:
    """Rows of kept episodes ordered by new episode (stable), and their new episode index."""
    old = table.column("episode_index").to_numpy()
    keys = np.fromiter(mapping, dtype=np.int64)
    by_key = np.argsort(keys)
    values = np.fromiter(mapping.values(), dtype=np.int64)[by_key]
    rows = np.flatnonzero(np.isin(old, keys))
    new = values[np.searchsorted(keys[by_key], old[rows])]
    order = np.argsort(new, kind="stable")
    return table.take(rows[order]), new[order]


def _episode_index_table(table: Any, lengths: NDArray[np.int64], new_index: NDArray) -> Any:
    """v3.0 ``meta/episodes`` rows renumbered and pointing at the single data file."""
    import pyarrow as pa

    replacements = {"episode_index": new_index} | episode_index_columns(lengths)
    starts, ends = replacements["dataset_from_index"], replacements["dataset_to_index"]
    index_values = {
        "stats/episode_index": [
            np.full((n, 1), e, np.float64) for n, e in zip(lengths, new_index, strict=True)
        ],
        "stats/index": [
            np.arange(a, b, dtype=np.float64)[:, None] for a, b in zip(starts, ends, strict=True)
        ],
    }
    for name in list(table.column_names):
        kind = table.schema.field(name).type
        values = replacements.get(name)
        prefix, _, stat = name.rpartition("/")
        if values is None and prefix in index_values:
            values = [_stat_values(v, stat) for v in index_values[prefix]]
            if values[0] is None:
                continue
        if values is not None:
            position = table.column_names.index(name)
            table = table.set_column(position, name, pa.array(list(values)).cast(kind))
    return table


def export_lerobot_v3(source: Path, staging: Path, kept_episode_index: NDArray[np.int64]) -> int:
    """Write the kept episodes of the v3.0 dataset ``source`` into ``staging``.

    All kept rows go to ``data/chunk-000/file-000.parquet`` and the episode index to
    ``meta/episodes/chunk-000/file-000.parquet`` (the layout of
    :func:`~calibra_engine.formats.lerobot.write.write_lerobot_v3_files`). Video files referenced by kept episodes
    are copied whole (episodes keep their ``from_timestamp``/``to_timestamp``), so no
    re-encoding is needed. Returns the number of video files copied.
    """
    import pyarrow.parquet as pq

    info = _read_json(source / "meta" / "info.json")
    mapping = {int(e): new for new, e in enumerate(kept_episode_index.tolist())}
    data, new_episode = _kept_rows(
        _read_all(sorted((source / "data").rglob("file-*.parquet"))), mapping
    )
    data = _renumbered(data, new_episode, 0)
    lengths = np.bincount(new_episode, minlength=len(mapping)).astype(np.int64)
    data_file = staging / V3_DATA_PATH.format(chunk_index=0, file_index=0)
    data_file.parent.mkdir(parents=True)
    pq.write_table(data, data_file)
    episodes, _ = _kept_rows(
        _read_all(sorted((source / "meta/episodes").rglob("*.parquet"))), mapping
    )
    episodes = _episode_index_table(episodes, lengths, np.arange(len(mapping), dtype=np.int64))
    (staging / V3_EPISODES_FILE).parent.mkdir(parents=True)
    pq.write_table(episodes, staging / V3_EPISODES_FILE)
    _copy_tree_files(source, staging, ("tasks.parquet", "tasks.jsonl"))
    write_json(staging / "meta/info.json", _updated_info(info, len(mapping), data.num_rows))
    if (source / "meta/stats.json").is_file():
        stats = _read_json(source / "meta/stats.json")
        write_json(staging / "meta/stats.json", recomputed_stats(stats, data))
    return _copy_v3_videos(source, staging, info, episodes)


def _copy_v3_videos(source: Path, staging: Path, info: dict, episodes: Any) -> int:
    template = info.get("video_path")
    n_copied = 0
    for key in _video_keys(info) if template else []:
        chunk_column, file_column = f"videos/{key}/chunk_index", f"videos/{key}/file_index"
        if chunk_column not in episodes.column_names:
            continue
        pairs = set(
            zip(
                episodes.column(chunk_column).to_pylist(),
                episodes.column(file_column).to_pylist(),
                strict=True,
            )
        )
        for chunk, file in sorted(pairs):
            relative = template.format(video_key=key, chunk_index=chunk, file_index=file)
            if (source / relative).is_file():
                (staging / relative).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source / relative, staging / relative)
                n_copied += 1
    return n_copied
