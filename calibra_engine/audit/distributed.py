"""Ray Data backend of the streaming audit: the per-chunk metric pass on Ray workers.

The driver plans the chunks and measures the reference sample exactly as the local
streaming audit does; Ray Data maps :func:`calibra_engine.audit.chunk_scoring.score_chunk` over
a dataset of ``(start, stop)`` chunk rows (``map_batches``, one chunk per call), and the
driver gathers the per-episode summaries and reduces them (duplicates, verdicts, dataset
metrics, selection). Same function, same chunks, same reference: the report equals the
local backend's. Summaries travel as ``.npz`` bytes (``allow_pickle=False``).

Ray is an optional extra: ``pip install 'calibra[ray]'``. No cluster code lives here:
``address`` is handed to ``ray.init`` (``None`` starts or joins a local instance,
``"auto"`` joins the cluster this machine belongs to, ``"ray://head:10001"`` a remote one).
"""

from __future__ import annotations

import io
import logging
import warnings
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from calibra_engine.audit.chunk_scoring import (
    ChunkContext,
    ChunkSummary,
    EpisodeSource,
    score_chunk,
)
from calibra_engine.errors import CalibraError, MissingDependencyError
from calibra_engine.metrics._segments import StepRanges

__all__ = ["ray_map_chunks", "summary_from_bytes", "summary_to_bytes"]

INSTALL_HINT = "pip install 'calibra[ray]'"
_ARRAYS = (
    "episode_index",
    "lengths",
    "dead_dims",
    "content_hash",
    "fingerprints",
    "action_counts",
    "moments",
)


def summary_to_bytes(summary: ChunkSummary) -> bytes:
    """A :class:`ChunkSummary` as ``.npz`` bytes (plain arrays; no pickled objects)."""
    arrays: dict[str, np.ndarray] = {name: getattr(summary, name) for name in _ARRAYS}
    arrays["start"] = np.array(summary.start)
    arrays["timestamps_synthesized"] = np.array(summary.timestamps_synthesized)
    arrays["warnings"] = np.array(summary.warnings, dtype=str)
    if summary.state_counts is not None:
        arrays["state_counts"] = summary.state_counts
    for name, values in summary.values.items():
        arrays[f"values.{name}"] = values
    for kind, ranges in summary.ranges.items():
        arrays[f"ranges.{kind}.position"] = ranges.episode_position
        arrays[f"ranges.{kind}.start"] = ranges.start_step
        arrays[f"ranges.{kind}.stop"] = ranges.stop_step
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def summary_from_bytes(data: bytes) -> ChunkSummary:
    """Inverse of :func:`summary_to_bytes`."""
    with np.load(io.BytesIO(data), allow_pickle=False) as stored:
        arrays = {name: stored[name] for name in stored.files}
    values = {k.split(".", 1)[1]: v for k, v in arrays.items() if k.startswith("values.")}
    kinds = dict.fromkeys(k.split(".")[1] for k in arrays if k.startswith("ranges."))
    ranges = {
        kind: StepRanges(
            arrays[f"ranges.{kind}.position"],
            arrays[f"ranges.{kind}.start"],
            arrays[f"ranges.{kind}.stop"],
        )
        for kind in kinds
    }
    return ChunkSummary(
        start=int(arrays["start"]),
        values=values,
        ranges=ranges,
        state_counts=arrays.get("state_counts"),
        timestamps_synthesized=bool(arrays["timestamps_synthesized"]),
        warnings=tuple(str(w) for w in arrays["warnings"]),
        **{name: arrays[name] for name in _ARRAYS},
    )


def _import_ray() -> Any:
    try:
        import ray
        import ray.data
    except ImportError as err:
        raise MissingDependencyError(
            f"--backend ray needs Ray Data, which is not installed: {INSTALL_HINT}"
        ) from err
    return ray


def _reraise_worker_error(rows: list[dict[str, Any]]) -> None:
    """Raise, on the driver, the first CalibraError a worker reported (same class, message)."""
    from calibra_engine import errors

    failed = [row for row in rows if row["error_type"]]
    if failed:
        first = min(failed, key=lambda row: int(row["start"]))
        kind = getattr(errors, str(first["error_type"]), CalibraError)
        raise kind(str(first["error"]))


def ray_map_chunks(*, address: str | None = None, num_cpus: int | None = None) -> Any:
    """A ``map_chunks`` for :func:`calibra_engine.audit.streaming.audit_streaming` that uses Ray.

    Parameters
    ----------
    address : str or None, default=None
        Passed to ``ray.init`` when Ray is not initialized yet (None: a local instance).
    num_cpus : int or None, default=None
        CPUs of a local instance started here (ignored when joining a cluster).

    Returns
    -------
    callable
        ``(source, [(start, stop), ...], context) -> list of ChunkSummary`` in chunk order.

    Raises
    ------
    MissingDependencyError
        Ray is not installed (names ``pip install 'calibra[ray]'``).
    """
    ray = _import_ray()

    def run(
        source: EpisodeSource, pairs: Sequence[tuple[int, int]], context: ChunkContext
    ) -> Iterable[ChunkSummary]:
        with warnings.catch_warnings():  # Ray's own deprecation notices, not the user's
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"ray(\.|$)")
            _connect(ray, address=address, num_cpus=num_cpus)
            rows = _map(ray, source, pairs, context)
        rows.sort(key=lambda row: int(row["start"]))
        return [summary_from_bytes(row["summary"]) for row in rows]

    return run


def _connect(ray: Any, *, address: str | None, num_cpus: int | None) -> None:
    if not ray.is_initialized():
        options: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.WARNING,
        }
        if address is None and num_cpus is not None:
            options["num_cpus"] = num_cpus
        ray.init(address=address, **options)
    ray.data.DataContext.get_current().enable_progress_bars = False
    logging.getLogger("ray.data").setLevel(logging.WARNING)


def _map(
    ray: Any, source: EpisodeSource, pairs: Sequence[tuple[int, int]], context: ChunkContext
) -> list[dict[str, Any]]:
    """``score_chunk`` over a Ray dataset of chunk rows, one chunk per ``map_batches`` call."""

    def score(rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        encoded, error_types, messages = [], [], []
        for start, stop in zip(rows["start"], rows["stop"], strict=True):
            try:  # a user error travels back as data: Ray would keep only its text
                encoded.append(
                    summary_to_bytes(score_chunk(source, int(start), int(stop), context))
                )
                error_types.append("")
                messages.append("")
            except CalibraError as err:
                encoded.append(b"")
                error_types.append(type(err).__name__)
                messages.append(str(err))
        return {
            "start": rows["start"],
            "summary": np.array(encoded, dtype=object),
            "error_type": np.array(error_types, dtype=object),
            "error": np.array(messages, dtype=object),
        }

    items = [{"start": start, "stop": stop} for start, stop in pairs]
    dataset = ray.data.from_items(items, override_num_blocks=max(1, len(items)))
    rows = dataset.map_batches(score, batch_size=1).take_all()
    _reraise_worker_error(rows)
    return rows
