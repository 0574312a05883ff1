"""Coreset plans: one ranked order per (dataset, strategy); any retention is a prefix of it.

A :class:`CoresetPlan` holds the rank order over the episodes that survive rejection
(non-finite features always; the stage-1 quality filter for the filtering strategies), the
k-center radius after each pick for the diversity strategies, and the features used. A
:class:`Selection` is the first K of the order plus, for every eligible episode left out,
its distance to the nearest selected one; manual marks (:mod:`calibra_engine.coreset.marks`)
force episodes in (first, within the budget) or out (reason ``manual``). Strategies live in
the registry of :mod:`calibra_engine.coreset.strategies`; they and the ``auto`` rule are
documented in ``docs/prune.md``. The ``keep`` rule is :mod:`calibra_engine.coreset.keep`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from calibra_engine.batch import EpisodeBatch
from calibra_engine.coreset.features import EpisodeFeatures, episode_features
from calibra_engine.coreset.keep import DEFAULT_KEEP, Keep, n_for_keep
from calibra_engine.coreset.marks import MANUAL_REASON, MarkedOrder, Marks
from calibra_engine.coreset.quality import quality_filter
from calibra_engine.coreset.strategies import (
    AUTO,
    DIVERSITY_STRATEGIES,
    FILTERING_STRATEGIES,
    REGISTRY,
    STRATEGIES,
    RankInput,
    auto_strategy,
)
from calibra_engine.errors import OptionError
from calibra_engine.reports import DiagnosticReport

__all__ = [
    "DEFAULT_KEEP",
    "DIVERSITY_STRATEGIES",
    "FILTERING_STRATEGIES",
    "STRATEGIES",
    "CoresetPlan",
    "MarkedOrder",
    "Selection",
    "n_for_keep",
    "plan_coreset",
]


def _no_episodes() -> NDArray[np.int64]:
    return np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class Selection:
    """The first ``K`` episodes of a plan and what was left out.

    Attributes
    ----------
    selected : ndarray of int64, shape (K,)
        Episode positions in rank order.
    not_selected : ndarray of int64
        Eligible positions outside the selection, ascending.
    filtered : dict of int to str
        Rejected positions (stage-1 filter, non-finite features, or a manual drop with
        reason :data:`~calibra_engine.coreset.marks.MANUAL_REASON`) and their reasons.
    nearest_selected_distance : ndarray of float64, shape like ``not_selected``
        Feature-space distance from each not-selected episode to the nearest selected one
        (inf when no selected episode has finite features).
    nearest_selected : ndarray of int64, shape like ``not_selected``
        Position of that nearest selected episode.
    n_requested : int
        Episodes asked for; above ``len(selected)`` when fewer episodes were eligible, below
        it when more episodes were kept by hand than the budget holds.
    manual_keep : ndarray of int64
        Positions kept by hand (the first entries of ``selected``), ascending.
    manual_drop : ndarray of int64
        Positions dropped by hand (also in ``filtered``), ascending.
    """

    selected: NDArray[np.int64]
    not_selected: NDArray[np.int64]
    filtered: dict[int, str]
    nearest_selected_distance: NDArray[np.float64]
    nearest_selected: NDArray[np.int64]
    n_requested: int
    manual_keep: NDArray[np.int64] = field(default_factory=_no_episodes)
    manual_drop: NDArray[np.int64] = field(default_factory=_no_episodes)


@dataclass(frozen=True, eq=False)
class CoresetPlan:
    """A ranked order of the eligible episodes for one strategy (see module docstring).

    Attributes
    ----------
    order : ndarray of int64, shape (m,)
        Episode positions in rank order (m = eligible episodes, or ``max_rank``).
    filtered : dict of int to str
        Position -> reason for every rejected episode.
    radius : ndarray of float64, shape (m,)
        k-center covering radius of the eligible episodes after each pick (feature units);
        NaN for strategies that are not greedy farthest-point orders.
    features : EpisodeFeatures
    strategy : str
        The strategy used (``auto`` resolved).
    strategy_reason : str
        Why ``auto`` chose it; a one-line description otherwise.
    n_episodes, n_eligible : int
    seed : int or None
    episode_index : ndarray of int64, shape (n_episodes,)
        The source's episode numbers by position (what users see).
    """

    order: NDArray[np.int64]
    filtered: dict[int, str]
    radius: NDArray[np.float64]
    features: EpisodeFeatures
    strategy: str
    strategy_reason: str
    n_episodes: int
    n_eligible: int
    seed: int | None = None
    episode_index: NDArray[np.int64] | None = None

    def n_for_keep(self, keep: Keep) -> int:
        """Episodes requested by ``keep`` (fraction of ALL episodes, or a count)."""
        return n_for_keep(keep, self.n_episodes)

    def positions_of(self, episode_indexes: frozenset[int]) -> NDArray[np.int64]:
        """Positions of source episode numbers, ascending.

        Raises
        ------
        OptionError
            A number that is not an episode of the dataset (the first few are named).
        """
        index = _episode_numbers(self)
        wanted = np.array(sorted(episode_indexes), dtype=np.int64)
        found = np.isin(wanted, index)
        if not found.all():
            missing = ", ".join(str(e) for e in wanted[~found][:5])
            raise OptionError(
                f"marked episodes not in the dataset: {missing} (episode numbers run "
                f"{int(index.min())}..{int(index.max())})"
            )
        return np.sort(np.flatnonzero(np.isin(index, wanted))).astype(np.int64)

    def marked_order(self, marks: Marks | None = None) -> MarkedOrder:
        """The order and rejections once ``marks`` apply (what every selection is a prefix of).

        Forced keeps come first (ascending position), then the plan's order without the
        marked episodes; forced drops join the rejections with reason ``manual`` and a
        forced keep leaves them.

        Raises
        ------
        OptionError
            A marked episode is not in the dataset.
        """
        marks = marks or Marks()
        forced, dropped = self.positions_of(marks.keep), self.positions_of(marks.drop)
        forced_set = set(forced.tolist())
        filtered = {p: r for p, r in self.filtered.items() if p not in forced_set}
        filtered.update(dict.fromkeys(dropped.tolist(), MANUAL_REASON))
        eligible = np.ones(self.n_episodes, dtype=bool)
        eligible[list(filtered)] = False
        eligible[forced] = False
        rest = self.order[eligible[self.order]]
        return MarkedOrder(
            order=np.concatenate([forced, rest]).astype(np.int64),
            filtered=dict(sorted(filtered.items())),
            manual_keep=forced,
            manual_drop=dropped,
            n_available=int(forced.size + eligible.sum()),
        )

    def selection(self, keep: Keep, marks: Marks | None = None) -> Selection:
        """The first ``n_for_keep(keep)`` of the order (capped at the eligible episodes).

        With ``marks`` (:meth:`marked_order`): the forced keeps come first and count against
        the budget (all of them are kept, even beyond it); forced drops are rejections with
        reason ``manual``.

        Raises
        ------
        OptionError
            ``keep`` out of range, a marked episode not in the dataset, or more ranks than
            the plan computed (``max_rank``).
        """
        n_requested = self.n_for_keep(keep)
        marked = self.marked_order(marks)
        k = marked.n_selected(n_requested)
        if k > marked.order.size:
            raise OptionError(
                f"this plan ranks only the first {self.order.size} episodes; {k} requested "
                "(plan again with a larger max_rank)"
            )
        selected = marked.order[:k]
        eligible = np.ones(self.n_episodes, dtype=bool)
        eligible[list(marked.filtered)] = False
        eligible[selected] = False
        not_selected = np.flatnonzero(eligible).astype(np.int64)
        distance, nearest = nearest_selected(self.features.matrix, selected, not_selected)
        return Selection(
            selected, not_selected, marked.filtered, distance, nearest, n_requested,
            manual_keep=marked.manual_keep, manual_drop=marked.manual_drop,
        )  # fmt: skip


def _episode_numbers(plan: CoresetPlan) -> NDArray[np.int64]:
    if plan.episode_index is not None:
        return plan.episode_index
    return np.arange(plan.n_episodes, dtype=np.int64)


def nearest_selected(
    matrix: NDArray[np.float64], selected: NDArray[np.int64], queries: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Distance from each query row to its nearest selected row, and that row (KD-tree).

    Selected rows without finite features (kept by hand) never enter a distance; with none
    left every distance is inf and the nearest is the first selected episode.
    """
    if queries.size == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    usable = selected[np.isfinite(matrix[selected]).all(axis=1)]
    if usable.size == 0:
        return np.full(queries.size, np.inf), np.full(queries.size, selected[0], dtype=np.int64)
    distance, index = cKDTree(matrix[usable]).query(matrix[queries], k=1, workers=-1)
    return np.asarray(distance, dtype=np.float64), usable[np.asarray(index, dtype=np.int64)]


def _rejections(
    batch: EpisodeBatch,
    report: DiagnosticReport,
    features: EpisodeFeatures,
    *,
    filtering: bool,
    ldlj_policy: str | None = None,
) -> dict[int, str]:
    rejected = quality_filter(report, ldlj_policy=ldlj_policy) if filtering else {}
    n_bad = report.per_episode.get("n_non_finite_steps")
    for position in np.flatnonzero(~features.valid).tolist():
        if position not in rejected:
            detail = "" if n_bad is None else f": {int(n_bad[position])} steps hold NaN/inf"
            rejected[position] = f"non-finite features{detail} (never used in distances)"
    return dict(sorted(rejected.items()))


def _no_eligible_message(n_episodes: int, strategy: str, filtering: bool) -> str:
    if filtering:
        return (
            f"all {n_episodes} episodes were rejected by the stage-1 quality filter of "
            f"strategy '{strategy}' (FAIL verdicts or training-poisoning WARN flags; see "
            "calibra audit); use --strategy diversity to select without the filter"
        )
    return f"no episode has finite features: all {n_episodes} hold NaN or inf values"


def _rank(
    strategy: str,
    batch: EpisodeBatch,
    report: DiagnosticReport,
    matrix: NDArray[np.float64],
    eligible: NDArray[np.int64],
    *,
    n_select: int,
    seed: int | None,
    method: str,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Local order over ``eligible`` rows (indices into ``eligible``) and radius per pick."""
    data = RankInput(batch, report, matrix[eligible], eligible, n_select, seed, method)
    return REGISTRY[strategy].rank(data)


def plan_coreset(
    batch: EpisodeBatch,
    report: DiagnosticReport | None = None,
    *,
    strategy: str = "calibra",
    embeddings: NDArray | None = None,
    seed: int | None = None,
    method: str = "auto",
    keep: Keep | None = None,
    max_rank: int | None = None,
    pca_components: int | None = 16,
    ldlj_policy: str | None = None,
) -> CoresetPlan:
    """Rank the episodes of ``batch`` for coreset selection with ``strategy``.

    Parameters
    ----------
    batch : EpisodeBatch
    report : DiagnosticReport or None, default=None
        Audit of ``batch``; audited here (no bootstrap) when None.
    strategy : str, default="calibra"
        One of ``STRATEGIES``.
    embeddings : ndarray of shape (n_episodes, D) or None, default=None
        User features replacing the computed ones.
    seed : int or None, default=None
        None: deterministic start at the most central episode (and seed 0 for ``random``);
        an int: a random start drawn from it.
    method : {"auto", "exact", "approx"}, default="auto"
        Greedy permutation kernel (``select.select_order``; approximate above
        ``select.EXACT_MAX_N`` episodes).
    keep : float, int or None, default=None
        Retention budget, used only by ``auto`` (None: 0.3).
    max_rank : int or None, default=None
        Rank only the first ``max_rank`` episodes (default: all eligible, which the
        inspector's slider needs; the CLI passes its ``--keep``).
    pca_components : int or None, default=16
    ldlj_policy : str or None, default=None
        Stage 1 also rejects episodes past this policy's LDLJ threshold
        (:func:`~calibra_engine.coreset.quality.ldlj_rejections`); filtering strategies only.

    Returns
    -------
    CoresetPlan

    Raises
    ------
    OptionError
        Unknown strategy or method, bad ``keep``/``max_rank``/embeddings, or no eligible
        episode (the message suggests ``--strategy diversity``).
    """
    if strategy not in REGISTRY and strategy != AUTO:
        names = ", ".join((*REGISTRY, AUTO))
        raise OptionError(f"unknown strategy {strategy!r}; expected one of {names}")
    if method not in ("auto", "exact", "approx"):
        raise OptionError(f"expected method 'auto', 'exact' or 'approx'; found {method!r}")
    if report is None:
        from calibra_engine.audit import audit_batch

        report = audit_batch(batch, dataset_metrics=False)
    n_requested = n_for_keep(DEFAULT_KEEP if keep is None else keep, batch.n_episodes)
    features = episode_features(
        batch,
        report if strategy == AUTO or REGISTRY[strategy].features_use_report else None,
        pca_components=pca_components,
        embeddings=embeddings,
    )
    reason = REGISTRY[strategy].description if strategy in REGISTRY else ""
    if strategy == AUTO:
        clean = _rejections(batch, report, features, filtering=True, ldlj_policy=ldlj_policy)
        strategy, reason = auto_strategy(batch.n_episodes - len(clean), n_requested)
    filtering = REGISTRY[strategy].filtering
    filtered = _rejections(batch, report, features, filtering=filtering, ldlj_policy=ldlj_policy)
    keep_mask = np.ones(batch.n_episodes, dtype=bool)
    keep_mask[list(filtered)] = False
    eligible = np.flatnonzero(keep_mask).astype(np.int64)
    if eligible.size == 0:
        raise OptionError(_no_eligible_message(batch.n_episodes, strategy, filtering))
    if max_rank is not None and max_rank < 1:
        raise OptionError(f"max_rank must be at least 1; found {max_rank}")
    n_select = eligible.size if max_rank is None else min(max_rank, eligible.size)
    local, radius = _rank(
        strategy,
        batch,
        report,
        features.matrix,
        eligible,
        n_select=n_select,
        seed=seed,
        method=method,
    )
    return CoresetPlan(
        order=eligible[local],
        filtered=filtered,
        radius=np.asarray(radius, dtype=np.float64),
        features=features,
        strategy=strategy,
        strategy_reason=reason,
        n_episodes=batch.n_episodes,
        n_eligible=int(eligible.size),
        seed=seed,
        episode_index=np.asarray(batch.episode_index, dtype=np.int64),
    )
