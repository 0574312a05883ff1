"""The audit: load → per-episode metrics → claim flags and verdicts → dataset metrics with CIs."""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from calibra_engine import __version__
from calibra_engine.audit.coverage_summary import coverage_summaries
from calibra_engine.audit.dataset_metrics import summarize_episode_values
from calibra_engine.audit.dataset_warnings import (
    angle_warnings,
    clock_warnings,
    control_warnings,
    hold_warnings,
    reference_warnings,
)
from calibra_engine.audit.duplicates import batch_links, group_duplicates, novelty
from calibra_engine.audit.episode_metrics import compute_episode_metrics
from calibra_engine.audit.reference import AuditReference, measure_reference
from calibra_engine.audit.scoring import score_before_duplicates, score_episodes
from calibra_engine.background import SideBySide
from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.claims.evidence import claim_confidences
from calibra_engine.errors import OptionError
from calibra_engine.metrics.exact_neighbors import EXACT_MAX_ROWS
from calibra_engine.metrics.scales import dataset_scales
from calibra_engine.reports import DiagnosticReport

__all__ = [
    "AuditReference",
    "audit_batch",
    "audit_path",
    "dataset_facts",
    "measure_reference",
]


def dataset_facts(batch: EpisodeBatch) -> dict:
    """The ``dataset`` block of a report: source, sizes, rate, names, load warnings."""
    return {
        "format": batch.source.format,
        "path": batch.source.path,
        "version": batch.source.version,
        "episodes": batch.n_episodes,
        "steps": batch.n_steps,
        "fps_hz": batch.fps_hz,
        "timestamps_synthesized": batch.timestamps_synthesized,
        "action_dims": int(batch.action.shape[1]),
        "state_dims": None if batch.state is None else int(batch.state.shape[1]),
        "action_names": list(batch.action_names),
        "state_names": list(batch.state_names) if batch.state is not None else [],
        "warnings": list(batch.warnings),
    }


def needs_tree_search(n_episodes: int | None) -> bool:
    """Whether the duplicate search of ``n_episodes`` uses scipy's k-d tree (above 8,192)."""
    return n_episodes is not None and n_episodes > EXACT_MAX_ROWS


def import_tree_search() -> None:
    """Import what the k-d tree duplicate search needs (scipy.spatial).

    ~0.34 s of GIL-bound work, 0.7-0.9 s inside a busy audit, where it sits on the critical
    path (the duplicate search): :func:`tree_search_import_beside` runs it beside the load.
    """
    importlib.import_module("scipy.spatial")


@contextlib.contextmanager
def tree_search_import_beside(path: str | Path, *, format: str = "auto") -> Iterator[None]:
    """A block (the dataset's load, then its audit) beside which scipy's k-d tree is imported.

    Only when the dataset's metadata declares more than 8,192 episodes
    (:func:`~calibra_engine.formats.detect.declared_episode_count`); the import ends before
    the block does, and the duplicate search, if it comes first, waits for it.
    """
    from calibra_engine.formats.detect import declared_episode_count

    with SideBySide() as side:
        if needs_tree_search(declared_episode_count(path, format=format)):
            side.start(import_tree_search)
        yield


def audit_batch(
    batch: EpisodeBatch,
    *,
    claims: ClaimSet | None = None,
    reference: AuditReference | None = None,
    rng: int = 0,
    n_resamples: int = 1000,
    dataset_metrics: bool = True,
) -> DiagnosticReport:
    """Audit every episode of ``batch``.

    Parameters
    ----------
    batch : EpisodeBatch
    claims : ClaimSet or None, default=None
        Thresholds; the registry in ``claims/`` when None.
    reference : AuditReference or None, default=None
        Dataset scales and fences to score against; measured on ``batch`` when None
        (``calibra watch`` passes the dataset recorded so far).
    rng : int, default=0
        Seed of the bootstrap.
    n_resamples : int, default=1000
        Bootstrap resamples over episodes.
    dataset_metrics : bool, default=True
        Compute the dataset-level means with CIs (off for single-episode scoring).

    Returns
    -------
    DiagnosticReport

    Raises
    ------
    OptionError
        ``n_resamples`` < 10.
    """
    if dataset_metrics and n_resamples < 10:
        raise OptionError(f"n_resamples must be at least 10; got {n_resamples}")
    claims = load_claims() if claims is None else claims
    scales = dataset_scales(batch) if reference is None else reference.scales
    # the duplicate search and the coverage summaries need only the scales: they run beside
    # the rest of the reference, the per-episode kernels and the non-duplicate verdicts
    # (numpy releases the GIL)
    with SideBySide() as side:
        searching = side.start(batch_links, batch, scales, claims)
        coverage = None
        if dataset_metrics:
            coverage = side.start(
                coverage_summaries, batch, scales=scales, n_resamples=n_resamples, rng=rng
            )
        reference = measure_reference(batch, scales) if reference is None else reference
        metrics = compute_episode_metrics(batch, reference=reference, claims=claims)
        confidences = claim_confidences(claims)
        first = score_before_duplicates(batch, metrics, claims, confidences=confidences)
        holds = hold_warnings(batch, scales)  # while the duplicate search finishes
        links = searching.result()
        metrics.values["novelty"] = novelty(links.nearest_distance)
        scored = score_episodes(
            batch,
            metrics,
            claims,
            assign=lambda rank: group_duplicates(links, rank, np.asarray(batch.episode_index)),
            confidences=confidences,
            first=first,
        )
        summaries = {}
        if coverage is not None:
            summaries = summarize_episode_values(scored.values, n_resamples=n_resamples, rng=rng)
            summaries.update(coverage.result())
    return DiagnosticReport(
        dataset=_with_warnings(
            dataset_facts(batch),
            [
                *reference_warnings(reference, batch.action_names, batch.n_episodes),
                *control_warnings(batch.source.control, scored.episodes),
                *holds,
                *angle_warnings(batch),
                *clock_warnings(batch, scales),
            ],
        ),
        metrics=summaries,
        episodes=scored.episodes,
        per_episode=scored.values,
        seed=rng,
        claims_used=[c.id for c in claims.claims] + [c.id for c in claims.checks],
        calibra_version=__version__,
        duplicate_groups=scored.groups,
    )


def _with_warnings(facts: dict, warnings: list[str]) -> dict:
    facts["warnings"] = [*facts["warnings"], *warnings]
    return facts


def audit_path(
    path: str | Path,
    *,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    control: str | None = None,
    **options: object,
) -> DiagnosticReport:
    """Load the dataset at ``path`` and audit it (``options`` go to :func:`audit_batch`).

    ``format``, ``action_key``, ``state_key``, ``progress`` and ``control`` go to
    :func:`~calibra_engine.formats.load_dataset`.
    """
    from calibra_engine.formats import load_dataset

    with tree_search_import_beside(path, format=format):
        batch = load_dataset(
            path,
            format=format,
            action_key=action_key,
            state_key=state_key,
            progress=progress,
            control=control,
        )
        return audit_batch(batch, **options)  # inside: it need not wait for the import
