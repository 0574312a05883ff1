"""Larger-than-memory audits: bounded chunks of whole episodes scored against a sampled reference.

Two passes over the data, never holding all steps:

1. **Reference.** ``measure_reference`` runs on an evenly spaced sample of at most
   ``max_reference_episodes`` episodes (and as many steps as one chunk may hold); the
   sample also fixes the entropy histogram bins, the fingerprint origin and, when the full
   fingerprints would not fit the budget, a PCA basis for them.
2. **Chunks.** Episodes are read in chunks sized from ``max_memory_bytes`` and scored with
   :func:`calibra_engine.audit.chunk_scoring.score_chunk`; only per-episode values and compact
   summaries are kept. Duplicates, novelty, entropies and the PCA share are then reduced
   over all episodes, and verdicts and dataset metrics come from the per-episode table as
   in :func:`calibra_engine.audit.audit_batch`.

Where it can differ from the in-memory audit: the reference (scales, fences, histogram
range) comes from the sample — except the length fence, measured on every episode's length
from the source's index — so when the sample does not hold every episode, values
that compare an episode with the dataset can move slightly; exact duplicates are matched
by 64-bit hash without an element-wise check; PCA-reduced fingerprints (huge datasets)
make near-duplicate distances those of the projection. With every episode in the sample,
per-episode values and verdicts equal the in-memory ones (tests/test_streaming.py).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.chunk_scoring import ChunkContext, ChunkSummary, EpisodeSource
from calibra_engine.audit.streaming_report import gathered_report
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.errors import OptionError
from calibra_engine.reports import DiagnosticReport

__all__ = [
    "BatchSource",
    "ChunkRun",
    "audit_streaming",
    "chunk_bounds",
    "open_source",
    "parse_memory",
    "reference_positions",
]

DEFAULT_MAX_MEMORY_BYTES = 2 << 30
_UNITS = {"": 1, "B": 1, "K": 10**3, "M": 10**6, "G": 10**9, "T": 10**12}
_MEMORY = re.compile(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)(I?)B?\s*", re.IGNORECASE)
# interpreter + numpy/scipy/pyarrow/sklearn, measured ~300-450 MB; a constant (not the live
# RSS) keeps the chunk plan, and so the report, the same from run to run
_PROCESS_BYTES = 450 << 20
_STEP_BYTES, _STEP_BYTES_PER_DIM = 320, 32  # peak working memory per step of one chunk
_SUMMARY_SHARE = 0.5  # of the budget left after the process, for the per-episode summaries
_MIN_CHUNK_STEPS = 10_000


def parse_memory(text: str | int) -> int:
    """Bytes from ``"2GB"``, ``"512MB"``, ``"1.5GiB"`` or a plain integer.

    Raises
    ------
    OptionError
        Not a size.
    """
    if isinstance(text, int):
        return text
    match = _MEMORY.fullmatch(text)
    if match is None:
        raise OptionError(f"expected a memory size like 2GB, 512MB or 1.5GiB; found {text!r}")
    number, unit, binary = float(match.group(1)), match.group(2).upper(), match.group(3)
    factor = 1024 ** " KMGT".index(unit) if binary and unit else _UNITS[unit]
    return int(number * factor)


class BatchSource:
    """An in-memory :class:`EpisodeBatch` served as chunks (tests, benchmarks, Ray demos)."""

    def __init__(self, batch: EpisodeBatch) -> None:
        self.batch = batch
        self.warnings: tuple[str, ...] = tuple(batch.warnings)

    @property
    def episode_lengths(self) -> NDArray[np.int64]:
        """Steps per episode, shape (n_episodes,)."""
        return self.batch.lengths

    @property
    def episode_task_index(self) -> NDArray[np.int64] | None:
        """Task of each episode, or None."""
        return self.batch.task_index

    def read_range(self, start: int, stop: int) -> EpisodeBatch:
        """Episodes ``start..stop-1``."""
        return replace(self.batch.select(np.arange(start, stop)), warnings=())

    def read_positions(self, positions: NDArray[np.int64]) -> EpisodeBatch:
        """Episodes at ``positions``."""
        return replace(self.batch.select(positions), warnings=())

    def final_warnings(self, episode_index: NDArray, lengths: NDArray) -> list[str]:
        """No metadata to cross-check."""
        return []


def open_source(
    path: str | os.PathLike[str],
    *,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
    control: str | None = None,
) -> EpisodeSource:
    """A chunked reader for the dataset at ``path`` (LeRobot v2.1/v3.0).

    ``control`` sets what the actions command in every chunk, as in
    :func:`~calibra_engine.formats.detect.load_dataset`.

    Raises
    ------
    OptionError
        The dataset is not LeRobot (other adapters load whole files), or ``control`` is
        not one of :data:`~calibra_engine.formats.detect.CONTROLS`.
    DatasetError, SchemaError
        From detection or :func:`~calibra_engine.formats.lerobot.chunks.plan_lerobot`.
    """
    from calibra_engine.formats.detect import check_control, detect_format
    from calibra_engine.formats.lerobot.chunks import plan_lerobot

    check_control(control)
    chosen = detect_format(path) if format == "auto" else format
    if chosen != "lerobot":
        raise OptionError(
            f"chunked audits (--max-memory, --backend ray) read LeRobot datasets; {path} is "
            f"{chosen}. Audit it without --max-memory, or convert it to LeRobot parquet"
        )
    chunks = plan_lerobot(path, action_key=action_key, state_key=state_key)
    return chunks if control is None else replace(chunks, control=control)


@dataclass(frozen=True)
class _Budget:
    chunk_steps: int
    n_fingerprint_components: int | None


def _budget(max_memory_bytes: int, n_episodes: int, n_dims: int, n_state_dims: int) -> _Budget:
    """Chunk size and fingerprint width that keep the audit under ``max_memory_bytes``."""
    free = max_memory_bytes - _PROCESS_BYTES
    all_dims = n_dims + n_state_dims
    per_episode = 4 * 32 * all_dims + 8 * (1 + n_dims + n_dims**2) + 8 * 40 + n_dims
    fingerprint_bytes = 32 * n_dims * (4 + 8)  # float32 kept + float64 during the search
    summary_budget = _SUMMARY_SHARE * free - n_episodes * per_episode
    components = None
    if n_episodes * fingerprint_bytes > summary_budget:
        components = max(8, int(summary_budget / (n_episodes * 12)))
        components = components if components < 32 * n_dims else None
    left = free - n_episodes * (per_episode + 12 * (components or 32 * n_dims))
    if left <= 0:
        raise OptionError(
            f"--max-memory {max_memory_bytes / 1e9:.2f} GB is too small for {n_episodes} "
            f"episodes: the process itself takes ~{_PROCESS_BYTES / 1e9:.2f} GB and the "
            "per-episode tables need more; raise it"
        )
    step_bytes = _STEP_BYTES + _STEP_BYTES_PER_DIM * all_dims
    return _Budget(max(_MIN_CHUNK_STEPS, int(left / step_bytes)), components)


def chunk_bounds(lengths: NDArray[np.int64], *, max_steps: int) -> NDArray[np.int64]:
    """Episode positions where chunks start, plus the end: shape (n_chunks + 1,).

    Each chunk holds whole episodes and at most ``max_steps`` steps (an episode longer
    than that gets a chunk of its own).
    """
    offsets = offsets_from_lengths(lengths)
    bounds = [0]
    while bounds[-1] < lengths.size:
        start = bounds[-1]
        stop = int(np.searchsorted(offsets, offsets[start] + max_steps, side="right")) - 1
        bounds.append(max(stop, start + 1))
    return np.asarray(bounds, dtype=np.int64)


def reference_positions(
    lengths: NDArray[np.int64], *, max_episodes: int, max_steps: int
) -> NDArray[np.int64]:
    """Evenly spaced episode positions whose lengths sum to at most ~``max_steps``.

    All positions when the dataset fits both limits.
    """
    n_episodes = lengths.size
    n_pick = min(n_episodes, max_episodes)
    while True:
        picks = np.unique(np.linspace(0, n_episodes - 1, n_pick).round().astype(np.int64))
        n_steps = int(lengths[picks].sum())
        if n_steps <= max_steps or n_pick <= 2:
            return picks
        n_pick = max(2, int(n_pick * max_steps / n_steps * 0.95))


@dataclass(frozen=True)
class ChunkRun:
    """How a streaming audit ran (written to the report's ``dataset.streaming``)."""

    backend: str
    n_chunks: int
    chunk_steps: int
    n_reference_episodes: int
    max_memory_bytes: int
    n_fingerprint_components: int | None

    def to_dict(self) -> dict:
        """JSON form."""
        return dict(self.__dict__)


MapChunks = Callable[
    [EpisodeSource, Sequence[tuple[int, int]], ChunkContext], Iterable[ChunkSummary]
]


def map_chunks_locally(
    source: EpisodeSource, bounds: Sequence[tuple[int, int]], context: ChunkContext
) -> Iterable[ChunkSummary]:
    """Score the chunks one after another in this process."""
    from calibra_engine.audit.chunk_scoring import score_chunk

    for start, stop in bounds:
        yield score_chunk(source, start, stop, context)


def audit_streaming(
    source: EpisodeSource,
    *,
    claims: ClaimSet | None = None,
    rng: int = 0,
    n_resamples: int = 1000,
    max_memory_bytes: int = DEFAULT_MAX_MEMORY_BYTES,
    max_chunk_steps: int | None = None,
    max_reference_episodes: int = 2000,
    max_reference_steps: int | None = None,
    map_chunks: MapChunks | None = None,
    backend: str = "local",
) -> DiagnosticReport:
    """Audit ``source`` chunk by chunk within ``max_memory_bytes`` (see module docstring).

    Parameters
    ----------
    source : EpisodeSource
        From :func:`open_source` or :class:`BatchSource`.
    claims : ClaimSet or None, default=None
    rng : int, default=0
        Bootstrap seed.
    n_resamples : int, default=1000
    max_memory_bytes : int, default=2 GiB
        Peak resident memory to aim for; sets the chunk size and the fingerprint width.
    max_chunk_steps : int or None, default=None
        Cap on steps per chunk (and per reference sample) below what the budget allows.
    max_reference_episodes : int, default=2000
        Episodes in the reference sample.
    max_reference_steps : int or None, default=None
        Steps in the reference sample; None allows as many as one chunk.
    map_chunks : callable or None, default=None
        ``(source, [(start, stop), ...], context) -> iterable of ChunkSummary`` in chunk
        order; None scores them in this process (:func:`map_chunks_locally`). The Ray
        backend passes :func:`calibra_engine.audit.distributed.ray_map_chunks`.
    backend : str, default="local"
        Name recorded in the report.

    Returns
    -------
    DiagnosticReport
        As ``audit_batch``'s, with ``dataset["streaming"]`` describing the run.

    Raises
    ------
    OptionError
        ``n_resamples`` < 10, or a budget too small for the per-episode tables.
    """
    from calibra_engine.audit.chunk_scoring import measure_context
    from calibra_engine.audit.reference import with_length_fence

    if n_resamples < 10:
        raise OptionError(f"n_resamples must be at least 10; got {n_resamples}")
    claims = load_claims() if claims is None else claims
    lengths = np.asarray(source.episode_lengths, dtype=np.int64)
    probe = source.read_range(0, 1)
    n_state = 0 if probe.state is None else probe.state.shape[1]
    budget = _budget(max_memory_bytes, lengths.size, probe.action.shape[1], n_state)
    chunk_steps = min(budget.chunk_steps, max_chunk_steps or budget.chunk_steps)
    picks = reference_positions(
        lengths, max_episodes=max_reference_episodes, max_steps=max_reference_steps or chunk_steps
    )
    sample = source.read_positions(picks)
    context = measure_context(
        sample, claims, n_fingerprint_components=budget.n_fingerprint_components
    )
    # the length fences over every episode's length and task (the source's index), not the
    # sample's
    tasks = getattr(source, "episode_task_index", None)  # sources written before it: none
    context = replace(context, reference=with_length_fence(context.reference, lengths, tasks))
    bounds = chunk_bounds(lengths, max_steps=chunk_steps)
    pairs = list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
    summaries = (map_chunks or map_chunks_locally)(source, pairs, context)
    run = ChunkRun(
        backend,
        len(pairs),
        chunk_steps,
        int(picks.size),
        int(max_memory_bytes),
        budget.n_fingerprint_components,
    )
    return gathered_report(
        summaries, source, sample, context, run.to_dict(), n_resamples=n_resamples, rng=rng
    )
