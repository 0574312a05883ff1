"""Select a coreset: the one engine call behind ``calibra prune`` and the inspector's exports.

:func:`select_coreset` plans (or reuses a plan), applies the ``keep`` rule
(:mod:`calibra_engine.coreset.keep`) and the manual marks, and returns a :class:`Coreset`
that writes the list, the summary, the JSON document and the filtered dataset copy. Both
front ends call it the same way; neither builds a selection of its own.

Examples
--------
>>> coreset = select_coreset(batch, report, keep=0.3, strategy="calibra")  # doctest: +SKIP
>>> coreset.write_list("coreset.json", dataset_path="data/")  # doctest: +SKIP
>>> coreset.export_dataset("data/", batch, "data_coreset")  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from calibra_engine.batch import EpisodeBatch
from calibra_engine.coreset.keep import DEFAULT_KEEP, Keep, n_for_keep
from calibra_engine.coreset.marks import Marks
from calibra_engine.coreset.plan import CoresetPlan, Selection, plan_coreset
from calibra_engine.coreset.summary import CoresetSummary, coreset_summary
from calibra_engine.errors import OptionError
from calibra_engine.reports import DiagnosticReport

__all__ = ["Coreset", "select_coreset"]


@dataclass(frozen=True, eq=False)
class Coreset:
    """A selected coreset and what it writes.

    Attributes
    ----------
    plan : CoresetPlan
    selection : Selection
    keep : float or int
        The ``keep`` value asked for (recorded in the list).
    marks : Marks
        The manual marks applied.
    summary_seed : int
        Seed of the summary's random-coverage baseline.
    """

    plan: CoresetPlan
    selection: Selection
    keep: Keep
    marks: Marks = field(default_factory=Marks)
    summary_seed: int = 0

    @cached_property
    def summary(self) -> CoresetSummary:
        """Counts, k-center radius and coverage vs random (computed once)."""
        return coreset_summary(self.plan, self.selection, seed=self.summary_seed)

    @property
    def selected_episodes(self) -> list[int]:
        """Source episode numbers of the selection, in rank order."""
        index = self.plan.episode_index
        positions = self.selection.selected.tolist()
        return positions if index is None else [int(index[p]) for p in positions]

    def document(self, *, dataset_path: str | Path) -> dict[str, Any]:
        """The coreset list as a JSON-ready dict (schema in docs/prune.md)."""
        from calibra_engine.coreset.export import coreset_document

        return coreset_document(
            self.plan, self.selection, dataset_path=dataset_path, keep=self.keep,
            summary=self.summary,
        )  # fmt: skip

    def write_list(self, path: str | Path, *, dataset_path: str | Path) -> Path:
        """Write the coreset list, JSON or CSV by suffix, atomically; returns the path."""
        from calibra_engine.coreset.export import write_coreset_list

        return write_coreset_list(
            self.plan, self.selection, path, dataset_path=dataset_path, keep=self.keep,
            summary=self.summary,
        )  # fmt: skip

    def export_dataset(
        self,
        source_path: str | Path,
        batch: EpisodeBatch,
        out_dir: str | Path,
        *,
        force: bool = False,
    ) -> Path:
        """Copy the selected episodes into a new dataset in the source format."""
        from calibra_engine.coreset.export import export_filtered_dataset

        return export_filtered_dataset(source_path, batch, self.selection, out_dir, force=force)


def select_coreset(
    batch: EpisodeBatch,
    report: DiagnosticReport | None = None,
    *,
    keep: Keep = DEFAULT_KEEP,
    strategy: str = "calibra",
    marks: Marks | None = None,
    plan: CoresetPlan | None = None,
    embeddings: Any = None,
    seed: int | None = None,
    method: str = "auto",
    pca_components: int | None = 16,
    ldlj_policy: str | None = None,
) -> Coreset:
    """Select the coreset of ``batch``: plan, apply ``keep`` and ``marks``, summarize lazily.

    Parameters
    ----------
    batch : EpisodeBatch
    report : DiagnosticReport or None, default=None
        Audit of ``batch`` (audited here when None and a plan is needed).
    keep : float or int, default=0.3
        Fraction in (0, 1] of all episodes or a count (:func:`~calibra_engine.coreset.keep.n_for_keep`).
    strategy : str, default="calibra"
        A registered strategy or ``auto``; ignored when ``plan`` is given.
    marks : Marks or None, default=None
        Manual keeps (selected first, within the budget) and drops (reason ``manual``).
    plan : CoresetPlan or None, default=None
        A plan of ``batch`` already computed (the inspector caches one per strategy and
        ranks every episode); None: plan here, ranking only as many as the budget needs.
    embeddings, seed, method, pca_components, ldlj_policy
        As :func:`~calibra_engine.coreset.plan.plan_coreset`.

    Returns
    -------
    Coreset

    Raises
    ------
    OptionError
        Bad ``keep``, strategy, method or marks; no eligible episode; a plan of another
        dataset.
    """
    marks = marks or Marks()
    n_keep = n_for_keep(keep, batch.n_episodes)  # validates keep before the work
    if plan is None:
        plan = plan_coreset(
            batch, report, strategy=strategy, embeddings=embeddings, seed=seed, method=method,
            keep=keep, max_rank=min(batch.n_episodes, n_keep + len(marks.drop)),
            pca_components=pca_components, ldlj_policy=ldlj_policy,
        )  # fmt: skip
    elif plan.n_episodes != batch.n_episodes:
        raise OptionError(
            f"the plan ranks {plan.n_episodes} episodes; the dataset has {batch.n_episodes}"
        )
    selection = plan.selection(keep, marks)
    return Coreset(plan, selection, keep, marks, summary_seed=0 if seed is None else seed)
