"""Coreset outputs: the ranked list (JSON/CSV), the LeRobot delete command, a filtered dataset copy."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shlex
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.atomic import write_text_atomic
from calibra_engine.batch import EpisodeBatch
from calibra_engine.coreset.marks import MANUAL_REASON
from calibra_engine.coreset.plan import CoresetPlan, Selection
from calibra_engine.coreset.summary import CoresetSummary, coreset_summary
from calibra_engine.errors import CalibraError, DatasetError, OptionError

__all__ = [
    "CORESET_SCHEMA_VERSION",
    "coreset_csv",
    "coreset_document",
    "export_filtered_dataset",
    "lerobot_delete_command",
    "write_coreset_list",
]

CORESET_SCHEMA_VERSION = "1.0"
EXPORT_NOTE = "calibra_export.json"


def _episode_index(plan: CoresetPlan) -> NDArray[np.int64]:
    if plan.episode_index is not None:
        return plan.episode_index
    return np.arange(plan.n_episodes, dtype=np.int64)


def _rejected(plan: CoresetPlan, selection: Selection) -> list[dict[str, Any]]:
    """One entry per rejected episode, in episode-position order."""
    index = _episode_index(plan)
    rows = {
        p: {
            "episode_index": int(index[p]),
            "reason": "manual" if reason == MANUAL_REASON else "filtered",
            "detail": reason,
        }
        for p, reason in selection.filtered.items()
    }
    for position, distance, nearest in zip(
        selection.not_selected.tolist(),
        selection.nearest_selected_distance.tolist(),
        selection.nearest_selected.tolist(),
        strict=True,
    ):
        rows[position] = {
            "episode_index": int(index[position]),
            "reason": "not_selected",
            "nearest_selected_distance": distance,
            "nearest_selected_episode": int(index[nearest]),
        }
    return [rows[p] for p in sorted(rows)]


def lerobot_delete_command(
    dataset_path: str | Path, deleted_episode_index: list[int], *, repo_id: str | None = None
) -> str:
    """The ``lerobot-edit-dataset`` call that deletes ``deleted_episode_index``.

    Flags as in LeRobot's ``src/lerobot/scripts/lerobot_edit_dataset.py`` and its
    "Using Dataset Tools" guide (cited in docs/prune.md): ``--repo_id``, ``--root`` (local
    dataset), ``--new_repo_id`` (write a new dataset instead of modifying the original),
    ``--operation.type delete_episodes``, ``--operation.episode_indices "[...]"``.
    """
    root = Path(dataset_path)
    name = repo_id or root.name
    indices = "[" + ", ".join(str(int(e)) for e in sorted(deleted_episode_index)) + "]"
    return " ".join(
        [
            "lerobot-edit-dataset",
            f"--repo_id {shlex.quote(name)}",
            f"--root {shlex.quote(str(root))}",
            f"--new_repo_id {shlex.quote(name + '_calibra')}",
            "--operation.type delete_episodes",
            f"--operation.episode_indices {shlex.quote(indices)}",
        ]
    )


def coreset_document(
    plan: CoresetPlan,
    selection: Selection,
    *,
    dataset_path: str | Path,
    keep: float | int | None = None,
    summary: CoresetSummary | None = None,
) -> dict[str, Any]:
    """The JSON document of a selection (schema in docs/prune.md)."""
    summary = coreset_summary(plan, selection) if summary is None else summary
    index = _episode_index(plan)
    kept = set(selection.selected.tolist())
    deleted = [int(index[p]) for p in range(plan.n_episodes) if p not in kept]
    return {
        "schema_version": CORESET_SCHEMA_VERSION,
        "dataset": str(dataset_path),
        "strategy": plan.strategy,
        "strategy_reason": plan.strategy_reason,
        "keep": keep,
        "n_requested": selection.n_requested,
        "seed": plan.seed,
        "selected": [int(index[p]) for p in selection.selected.tolist()],
        "rejected": _rejected(plan, selection),
        "summary": summary.to_dict(),
        "lerobot_delete_command": lerobot_delete_command(dataset_path, deleted)
        if deleted
        else None,
    }


def coreset_csv(plan: CoresetPlan, selection: Selection) -> str:
    """One row per episode: episode_index, status, rank, reason, nearest-selected distance."""
    index = _episode_index(plan)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "episode_index",
            "status",
            "rank",
            "reason",
            "nearest_selected_distance",
            "nearest_selected_episode",
        ]
    )
    rows = {
        p: [int(index[p]), "selected", rank, "", "", ""]
        for rank, p in enumerate(selection.selected.tolist(), start=1)
    }
    for entry in _rejected(plan, selection):
        position = int(np.flatnonzero(index == entry["episode_index"])[0])
        if entry["reason"] in ("filtered", "manual"):
            rows[position] = [entry["episode_index"], entry["reason"], "", entry["detail"], "", ""]
        else:
            distance = entry["nearest_selected_distance"]
            rows[position] = [
                entry["episode_index"],
                "not_selected",
                "",
                "",
                f"{distance:.6g}" if math.isfinite(distance) else "",
                entry["nearest_selected_episode"],
            ]
    for position in sorted(rows):
        writer.writerow(rows[position])
    return out.getvalue()


def write_coreset_list(
    plan: CoresetPlan,
    selection: Selection,
    path: str | Path,
    *,
    dataset_path: str | Path,
    keep: float | int | None = None,
    summary: CoresetSummary | None = None,
) -> Path:
    """Write the selection as JSON (``.json``) or CSV (``.csv``), atomically.

    Raises
    ------
    OptionError
        ``path`` ends in neither ``.json`` nor ``.csv``.
    """
    path = Path(path)
    if path.suffix == ".json":
        document = coreset_document(
            plan, selection, dataset_path=dataset_path, keep=keep, summary=summary
        )
        return write_text_atomic(path, json.dumps(document, indent=2, allow_nan=False) + "\n")
    if path.suffix == ".csv":
        return write_text_atomic(path, coreset_csv(plan, selection))
    raise OptionError(f"expected an output file ending in .json or .csv; found '{path.name}'")


def _check_destination(source: Path, out_dir: Path, *, force: bool) -> None:
    source, target = source.resolve(), out_dir.resolve()
    if target == source or target.is_relative_to(source) or source.is_relative_to(target):
        raise OptionError(
            f"the export directory {out_dir} overlaps the input dataset {source}; choose a "
            "directory outside it (the input is never modified)"
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise OptionError(f"expected a directory for the export; {out_dir} is a file")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise OptionError(
            f"export directory {out_dir} exists and is not empty; pass --force to replace it"
        )


def _write(source: Path, batch: EpisodeBatch, staging: Path, kept: NDArray[np.int64]) -> int:
    fmt, version = batch.source.format, str(batch.source.version or "")
    if fmt == "lerobot":
        from calibra_engine.formats.lerobot import export as export_lerobot

        if version.startswith("v3"):
            return export_lerobot.export_lerobot_v3(source, staging, kept)
        return export_lerobot.export_lerobot_v2(source, staging, kept)
    if fmt == "hdf5":
        from calibra_engine.coreset.export_hdf5 import export_hdf5

        if not source.is_file():
            raise OptionError(
                f"--export-dataset supports a single HDF5 file; {source} is a directory (its "
                "episodes were renumbered across files): export each file separately"
            )
        export_hdf5(source, staging, kept)
        return 0
    raise OptionError(
        f"--export-dataset supports LeRobot v2.1/v3.0 and HDF5; this dataset is {fmt}: use "
        "the coreset list (--out) instead"
    )


def export_filtered_dataset(
    source_path: str | Path,
    batch: EpisodeBatch,
    selection: Selection,
    out_dir: str | Path,
    *,
    force: bool = False,
) -> Path:
    """Write a copy of the dataset holding only ``selection.selected``, in the source format.

    Kept episodes stay in source order; LeRobot exports renumber them 0..k-1 (HDF5 keeps
    ``demo_N`` names). ``calibra_export.json`` at the export root maps new to source
    episode numbers. Everything is written to a temporary sibling directory that is
    renamed to ``out_dir`` at the end; the input is only read.

    Parameters
    ----------
    source_path : path
        The dataset the batch was loaded from.
    batch : EpisodeBatch
    selection : Selection
    out_dir : path
        Must not exist, be empty, or ``force`` must be set; must not overlap the input.
    force : bool, default=False
        Replace a non-empty ``out_dir``.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    OptionError
        Unsupported format, an overlapping or non-empty ``out_dir`` without ``force``.
    DatasetError
        A source file needed for the copy cannot be read.
    """
    source, out_dir = Path(source_path), Path(out_dir)
    _check_destination(source, out_dir, force=force)
    positions = np.sort(selection.selected)
    kept = np.asarray(batch.episode_index, dtype=np.int64)[positions]
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    except OSError as err:
        raise CalibraError(f"cannot create the export directory {out_dir}: {err}") from err
    try:
        n_videos = _write(source, batch, staging, kept)
        note = {
            "source": str(source),
            "source_episode_index": kept.tolist(),
            "n_video_files": n_videos,
        }
        (staging / EXPORT_NOTE).write_text(json.dumps(note, indent=2) + "\n")
        _replace(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out_dir


def _replace(staging: Path, out_dir: Path) -> None:
    if out_dir.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old.", dir=out_dir.parent))
        os.replace(out_dir, trash / out_dir.name)
        os.replace(staging, out_dir)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        try:
            os.replace(staging, out_dir)
        except OSError as err:
            raise DatasetError(f"cannot move the export into {out_dir}: {err}") from err
