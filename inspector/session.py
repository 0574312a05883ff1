"""One opened dataset: batch, audit report, coreset plans per strategy, the current selection.

Nothing here knows viser or Rerun; the panel and the streams read it. Plans are computed once
per strategy and cached, so a retention change is :meth:`SelectionIndex.class_ids` only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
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
    "parse_keep",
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


def parse_keep(text: str, n_episodes: int) -> int:
    """Episodes to keep from a ``--keep``-style value: ``0.3`` (fraction) or ``120`` (count).

    Raises
    ------
    OptionError
        Not a number, or a fraction outside (0, 1], or a count < 1.
    """
    text = text.strip()
    if text.isdigit():
        value = int(text)
    else:
        try:
            fraction = float(text)
        except ValueError as err:
            raise OptionError(
                f"keep must be a fraction in (0, 1] or an episode count; got {text!r}"
            ) from err
        if not 0 < fraction <= 1:
            raise OptionError(f"keep fraction must be in (0, 1]; got {fraction}")
        return max(1, round(fraction * n_episodes))
    if value < 1:
        raise OptionError(f"keep count must be at least 1; got {value}")
    return min(value, n_episodes)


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
        self.indexes[strategy] = SelectionIndex.from_order(
            plan.order, plan.filtered, self.n_episodes
        )
        self.planner_error = ""

    def class_ids(self) -> NDArray[np.uint16]:
        """Selection class per episode at the current retention, (n_episodes,)."""
        if self.index is None:
            return np.zeros(self.n_episodes, dtype=np.uint16)
        return self.index.class_ids(self.n_keep)

    def counts(self) -> dict[str, int]:
        """Selected / filtered / not-selected counts at the current retention."""
        if self.index is None:
            return {"selected": 0, "filtered": 0, "not_selected": self.n_episodes}
        return self.index.counts(self.n_keep)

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
    keep_rate: float = 0.3,
    progress: ProgressFn | None = None,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
) -> DatasetSession:
    """Load and audit ``path`` and plan its coreset for ``strategy``.

    Parameters
    ----------
    planner : Planner or None
        ``plan_coreset`` or a stand-in; None → no coreset (the panel says why).
    keep_rate : float, default=0.3
        Initial retention, fraction of all episodes.

    Raises
    ------
    CalibraError
        The dataset does not load (DatasetError and subclasses) or an option is bad.
    """
    from calibra_engine.audit import audit_batch
    from calibra_engine.formats import load_dataset

    batch = load_dataset(
        path, format=format, action_key=action_key, state_key=state_key, progress=progress
    )
    report = audit_batch(batch, dataset_metrics=False)
    session = DatasetSession(
        path=str(path),
        batch=batch,
        report=report,
        planner=planner,
        n_keep=max(1, round(keep_rate * batch.n_episodes)),
    )
    try:
        session.use_strategy(strategy)
    except (CalibraError, ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        # a plan can be impossible (e.g. one episode, no finite features); the audit stands
        session.planner_error = f"no coreset for strategy {strategy!r}: {err}"
    if planner is None:
        session.planner_error = "coreset planner not available in this installation"
    return session
