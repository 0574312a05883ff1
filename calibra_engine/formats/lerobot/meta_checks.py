"""LeRobot ``meta/`` cross-checks: totals in ``info.json`` and the episode index vs the files.

Files are trusted over ``meta/``; every disagreement becomes a warning, never an error
(used by :func:`~calibra_engine.formats.lerobot.layout.assemble` and the chunked plan).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.formats.lerobot.arrow_columns import column_vector
from calibra_engine.formats.paths import relative_name, walk_files

__all__ = ["check_episode_meta", "check_totals"]


def check_totals(info: dict[str, Any], n_episodes: int, n_steps: int) -> list[str]:
    """Warnings where ``total_episodes`` / ``total_frames`` in info.json differ from the data."""
    messages = []
    for key, found, word in (
        ("total_episodes", n_episodes, "episodes"),
        ("total_frames", n_steps, "frames"),
    ):
        declared = info.get(key)
        if isinstance(declared, int) and declared != found:
            messages.append(f"info.json declares {declared} {word}, {found} found")
    return messages


def check_episode_meta(
    root: Path, layout: str, episodes: NDArray[np.int64], lengths: NDArray[np.int64]
) -> list[str]:
    """Compare ``meta/episodes.jsonl`` (v2.1) or ``meta/episodes/*.parquet`` (v3.0) with the data."""
    if layout == "v2.1":
        source, table = "meta/episodes.jsonl", _episodes_jsonl(root / "meta" / "episodes.jsonl")
    else:
        source, table = (
            "meta/episodes/*.parquet",
            _episodes_parquet(root / "meta" / "episodes", root),
        )
    if isinstance(table, str):
        return [table]
    if table is None:
        return []
    meta_episodes, meta_lengths = table
    if np.array_equal(meta_episodes, episodes):  # the usual case: no set operations (100k: 0.1 s)
        return _length_messages(source, episodes, meta_lengths, lengths, np.arange(episodes.size))
    messages = []
    missing = np.setdiff1d(meta_episodes, episodes)
    if missing.size or meta_episodes.size != episodes.size:
        messages.append(
            f"{source} lists {meta_episodes.size} episodes, {episodes.size} found in data/"
            + (f" (missing: {_first(missing)})" if missing.size else "")
        )
    extra = np.setdiff1d(episodes, meta_episodes)
    if extra.size:
        messages.append(f"data/ holds episodes not listed in {source}: {_first(extra)}")
    _, meta_at, data_at = np.intersect1d(meta_episodes, episodes, return_indices=True)
    return messages + _length_messages(source, episodes, meta_lengths[meta_at], lengths, data_at)


def _length_messages(
    source: str,
    episodes: NDArray[np.int64],
    declared: NDArray[np.int64],
    lengths: NDArray[np.int64],
    data_at: NDArray[np.int64],
) -> list[str]:
    """The warning for episodes ``data_at`` whose ``declared`` lengths differ from the data."""
    differ = np.flatnonzero(declared != lengths[data_at])
    if not differ.size:
        return []
    shown = ", ".join(
        f"episode {int(episodes[data_at[i]])}: {int(declared[i])} declared, "
        f"{int(lengths[data_at[i]])} found"
        for i in differ[:5]
    )
    more = f" and {differ.size - 5} more" if differ.size > 5 else ""
    return [f"{source} lengths differ from the data for {differ.size} episodes ({shown}{more})"]


def _first(values: NDArray, n_shown: int = 10) -> str:
    shown = ", ".join(str(int(v)) for v in values[:n_shown])
    return shown + (f" and {values.size - n_shown} more" if values.size > n_shown else "")


def _episodes_jsonl(path: Path) -> tuple[NDArray, NDArray] | str | None:
    if not path.is_file():
        return None
    episodes, lengths = [], []
    with path.open(encoding="utf-8") as lines:
        for line_number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                episodes.append(int(record["episode_index"]))
                lengths.append(int(record["length"]))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                return (
                    f"meta/episodes.jsonl line {line_number} is not an episode record "
                    f"({type(err).__name__}: {err}); episode lengths not cross-checked"
                )
    return np.asarray(episodes, np.int64), np.asarray(lengths, np.int64)


def _episodes_parquet(directory: Path, root: Path) -> tuple[NDArray, NDArray] | str | None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not directory.is_dir():
        return None
    episodes, lengths = [], []
    for file in (
        f for f in walk_files(directory, root=root, max_depth=4) if f.suffix == ".parquet"
    ):
        try:  # ParquetFile, not read_table: pyarrow.dataset would import pandas (~0.3 s)
            with pq.ParquetFile(file) as parquet:
                missing = {"episode_index", "length"} - set(parquet.schema_arrow.names)
                if missing:
                    raise KeyError(f"no column {', '.join(sorted(missing))}")
                table = parquet.read(columns=["episode_index", "length"])
        except (pa.ArrowException, OSError, KeyError) as err:
            return f"cannot read {relative_name(file, root)} ({err}); episode lengths not cross-checked"
        episodes.append(
            column_vector(table.column("episode_index"), key="episode_index", where=str(file))
        )
        lengths.append(column_vector(table.column("length"), key="length", where=str(file)))
    if not episodes:
        return None
    return np.concatenate(episodes).astype(np.int64), np.concatenate(lengths).astype(np.int64)
