"""One opened dataset: batch, audit report, coreset plans per strategy, the current selection.

Nothing here knows viser or Rerun; the panel and the streams read it. Plans are computed once
per strategy and cached, so a retention change is :meth:`SelectionIndex.class_ids` only. The
``keep`` rule and the manual marks are the engine's (:mod:`calibra_engine.coreset.keep`,
:mod:`calibra_engine.coreset.marks`): the panel selects exactly what ``calibra prune`` and
:func:`calibra_engine.coreset.api.select_coreset` select.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.coreset.keep import DEFAULT_KEEP, Keep, n_for_keep, parse_keep
from calibra_engine.coreset.marks import Marks
from calibra_engine.coreset.strategies import STRATEGIES
from calibra_engine.errors import CalibraError, MissingDependencyError, OptionError
from calibra_engine.reports import DiagnosticReport
from inspector.classes import SelectionIndex

__all__ = [
    "STRATEGIES",
    "DatasetSession",
    "Planner",
    "default_planner",
    "open_session",
]

ProgressFn = Callable[[int, int], None]


class Planner(Protocol):
    """``plan_coreset``'s signature (calibra_engine.coreset.plan)."""

    def __call__(self, batch: EpisodeBatch, report: DiagnosticReport, *, strategy: str) -> Any:
        """Return a CoresetPlan (``order``, ``filtered``, ``features``, ``selection()``)."""


def default_planner() -> Planner:
    """The engine's ``plan_coreset``.

    Raises
    ------
    MissingDependencyError
        ``calibra_engine.coreset.plan`` is not importable in this installation.
    """
    try:
        from calibra_engine.coreset.plan import plan_coreset
    except ImportError as err:
        raise MissingDependencyError(
            "coreset planning is not available: calibra_engine.coreset.plan could not be "
            f"imported ({err})"
        ) from err
    return plan_coreset


@dataclass
class DatasetSession:
    """An opened dataset and what the inspector derived from it.

    Attributes
    ----------
    path : str
    batch : EpisodeBatch
    report : DiagnosticReport
    plans : dict of str to CoresetPlan
        Cached per strategy.
    strategy : str
    n_keep : int
        Episodes the retention control asks for (the selection holds at most ``n_ranked``).
    keep : float, int or None
        The ``keep`` value behind ``n_keep`` as entered (fraction or count; recorded in
        exports); None: ``n_keep`` itself.
    marks : Marks
        Manual keep / drop marks (source episode numbers).
    planner_error : str
        Why there is no coreset (empty when there is one).
    live_embedding : tuple of ndarray or None
        Live mode's (pca_2d, pca_3d) of the dataset so far, shown when there is no plan.
    """

    path: str
    batch: EpisodeBatch
    report: DiagnosticReport
    planner: Planner | None
    plans: dict[str, Any] = field(default_factory=dict)
    indexes: dict[str, SelectionIndex] = field(default_factory=dict)
    strategy: str = "calibra"
    n_keep: int = 1
    planner_error: str = ""
    live_embedding: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    keep: Keep | None = None
    marks: Marks = field(default_factory=Marks)

    @property
    def n_episodes(self) -> int:
        """Episodes in the dataset."""
        return self.batch.n_episodes

    @property
    def plan(self) -> Any | None:
        """Plan of the current strategy (None when planning failed)."""
        return self.plans.get(self.strategy)

    @property
    def index(self) -> SelectionIndex | None:
        """Selection index of the current strategy."""
        return self.indexes.get(self.strategy)

    @property
    def keep_value(self) -> Keep:
        """The ``keep`` of the current retention (as entered, else the count)."""
        return self.n_keep if self.keep is None else self.keep

    def set_keep(self, keep: Keep | str) -> int:
        """Retain ``keep`` (a fraction, a count, or their text); returns the count.

        Raises
        ------
        OptionError
            Not a number, or out of range for this dataset (the one ``keep`` rule).
        """
        value = parse_keep(keep) if isinstance(keep, str) else keep
        self.n_keep = n_for_keep(value, self.n_episodes)
        self.keep = value
        return self.n_keep

    def set_marks(self, marks: Marks) -> None:
        """Apply manual marks to every cached plan's selection index.

        Raises
        ------
        OptionError
            A marked episode is not in this dataset.
        """
        indexes = {name: self._index(plan, marks) for name, plan in self.plans.items()}
        self.marks, self.indexes = marks, indexes

    def _index(self, plan: Any, marks: Marks) -> SelectionIndex:
        if not hasattr(plan, "marked_order"):  # a stand-in planner's plan: no marks
            return SelectionIndex.from_order(plan.order, plan.filtered, self.n_episodes)
        marked = plan.marked_order(marks)
        return SelectionIndex.from_order(marked.order, marked.filtered, self.n_episodes)

    def mark_codes(self) -> NDArray[np.int8]:
        """Manual mark per episode position: 0 none, 1 keep, 2 drop, shape (n_episodes,)."""
        index = np.asarray(self.batch.episode_index)
        codes = np.zeros(index.size, dtype=np.int8)
        codes[np.isin(index, list(self.marks.keep))] = 1
        codes[np.isin(index, list(self.marks.drop))] = 2
        return codes

    @property
    def n_selected_budget(self) -> int:
        """The prefix the selection index keeps: the budget, or every forced keep if more."""
        return max(self.n_keep, len(self.marks.keep))

    def use_strategy(self, strategy: str) -> None:
        """Plan ``strategy`` (once; cached) and make it current.

        Raises
        ------
        OptionError
            Unknown strategy.
        """
        if strategy not in STRATEGIES:
            raise OptionError(f"strategy must be one of {', '.join(STRATEGIES)}; got {strategy!r}")
        self.strategy = strategy
        if strategy in self.plans or self.planner is None:
            return
        plan = self.planner(self.batch, self.report, strategy=strategy)
        self.plans[strategy] = plan
        self.indexes[strategy] = self._index(plan, self.marks)
        self.planner_error = ""

    def class_ids(self) -> NDArray[np.uint16]:
        """Selection class per episode at the current retention, (n_episodes,)."""
        if self.index is None:
            return np.zeros(self.n_episodes, dtype=np.uint16)
        return self.index.class_ids(self.n_selected_budget)

    def counts(self) -> dict[str, int]:
        """Selected / filtered / not-selected counts at the current retention."""
        if self.index is None:
            return {"selected": 0, "filtered": 0, "not_selected": self.n_episodes}
        return self.index.counts(self.n_selected_budget)

    def embedding(self) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """PCA 2-D (n, 2) and 3-D (n, 3) coordinates of the current plan (else of live mode).

        (None, None) when there is neither.
        """
        if self.plan is None:
            return self.live_embedding or (None, None)
        features = self.plan.features
        return np.asarray(features.pca_2d, np.float64), np.asarray(features.pca_3d, np.float64)


def open_session(
    path: str | Path,
    *,
    planner: Planner | None,
    strategy: str = "calibra",
    keep_rate: Keep = DEFAULT_KEEP,
    progress: ProgressFn | None = None,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
    control: str | None = None,
) -> DatasetSession:
    """Load and audit ``path`` and plan its coreset for ``strategy``.

    ``format``, ``action_key``, ``state_key`` and ``control`` go to ``load_dataset``.

    Parameters
    ----------
    planner : Planner or None
        ``plan_coreset`` or a stand-in; None → no coreset (the panel says why).
    keep_rate : float or int, default=0.3
        Initial retention: a fraction of all episodes or a count (the ``keep`` rule).

    Raises
    ------
    CalibraError
        The dataset does not load (DatasetError and subclasses) or an option is bad.
    """
    from calibra_engine.audit import audit_batch
    from calibra_engine.formats import load_dataset

    batch = load_dataset(
        path,
        format=format,
        action_key=action_key,
        state_key=state_key,
        progress=progress,
        control=control,
    )
    report = audit_batch(batch, dataset_metrics=False)
    session = DatasetSession(
        path=str(path),
        batch=batch,
        report=report,
        planner=planner,
    )
    session.set_keep(keep_rate)
    try:
        session.use_strategy(strategy)
    except (CalibraError, ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        # a plan can be impossible (e.g. one episode, no finite features); the audit stands
        session.planner_error = f"no coreset for strategy {strategy!r}: {err}"
    if planner is None:
        session.planner_error = "coreset planner not available in this installation"
    return session
