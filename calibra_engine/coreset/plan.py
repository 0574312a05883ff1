"""Coreset plans: one ranked order per (dataset, strategy); any retention is a prefix of it.

A :class:`CoresetPlan` holds the rank order over the episodes that survive rejection
(non-finite features always; the stage-1 quality filter for the filtering strategies), the
k-center radius after each pick for the diversity strategies, and the features used. A
:class:`Selection` is the first K of the order plus, for every eligible episode left out,
its distance to the nearest selected one. Strategies and the ``auto`` rule are documented
in ``docs/prune.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from calibra_engine.batch import EpisodeBatch
from calibra_engine.coreset.features import EpisodeFeatures, episode_features
from calibra_engine.coreset.quality import quality_filter, quality_scores
from calibra_engine.coreset.strategies import FILTERING_STRATEGIES, STRATEGIES
from calibra_engine.errors import OptionError
from calibra_engine.reports import DiagnosticReport

__all__ = [
    "DIVERSITY_STRATEGIES",
    "FILTERING_STRATEGIES",
    "STRATEGIES",
    "CoresetPlan",
    "Selection",
    "n_for_keep",
    "plan_coreset",
]

DIVERSITY_STRATEGIES = frozenset({"calibra", "diversity", "kcenter"})
DEFAULT_KEEP = 0.3


def n_for_keep(keep: float | int, n_episodes: int) -> int:
    """Episode count for ``keep``: a fraction in (0, 1] of ``n_episodes`` or an int count.

    A fraction rounds half up with a minimum of 1 (0.3 of 55 → 17; 0.3 of 4 → 1).

    Raises
    ------
    OptionError
        A fraction outside (0, 1], a count outside [1, n_episodes], or a bool.
    """
    if isinstance(keep, bool | np.bool_):
        raise OptionError(f"keep must be a fraction in (0, 1] or a count; found {keep!r}")
    if isinstance(keep, int | np.integer):
        if not 1 <= keep <= n_episodes:
            raise OptionError(
                f"keep must be a count in [1, {n_episodes}] (the dataset's episodes) or a "
                f"fraction in (0, 1]; found {keep}"
            )
        return int(keep)
    keep = float(keep)
    if not 0.0 < keep <= 1.0:
        raise OptionError(
            f"keep must be a fraction in (0, 1] or a count in [1, {n_episodes}]; found {keep:g}"
        )
    return max(1, min(n_episodes, int(np.floor(keep * n_episodes + 0.5))))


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
        Rejected positions (stage-1 filter or non-finite features) and their reasons.
    nearest_selected_distance : ndarray of float64, shape like ``not_selected``
        Feature-space distance from each not-selected episode to the nearest selected one.
    nearest_selected : ndarray of int64, shape like ``not_selected``
        Position of that nearest selected episode.
    n_requested : int
        Episodes asked for; above ``len(selected)`` when fewer episodes were eligible.
    """

    selected: NDArray[np.int64]
    not_selected: NDArray[np.int64]
    filtered: dict[int, str]
    nearest_selected_distance: NDArray[np.float64]
    nearest_selected: NDArray[np.int64]
    n_requested: int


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

    def n_for_keep(self, keep: float | int) -> int:
        """Episodes requested by ``keep`` (fraction of ALL episodes, or a count)."""
        return n_for_keep(keep, self.n_episodes)

    def selection(self, keep: float | int) -> Selection:
        """The first ``n_for_keep(keep)`` of the order (capped at the eligible episodes).

        Raises
        ------
        OptionError
            ``keep`` out of range, or more ranks than the plan computed (``max_rank``).
        """
        n_requested = self.n_for_keep(keep)
        k = min(n_requested, self.n_eligible)
        if k > self.order.size:
            raise OptionError(
                f"this plan ranks only the first {self.order.size} episodes; {k} requested "
                "(plan again with a larger max_rank)"
            )
        selected = self.order[:k]
        eligible = np.ones(self.n_episodes, dtype=bool)
        eligible[list(self.filtered)] = False
        eligible[selected] = False
        not_selected = np.flatnonzero(eligible).astype(np.int64)
        distance, nearest = nearest_selected(self.features.matrix, selected, not_selected)
        return Selection(
            selected, not_selected, dict(self.filtered), distance, nearest, n_requested
        )


def nearest_selected(
    matrix: NDArray[np.float64], selected: NDArray[np.int64], queries: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Distance from each query row to its nearest selected row, and that row (KD-tree)."""
    if queries.size == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    distance, index = cKDTree(matrix[selected]).query(matrix[queries], k=1, workers=-1)
    return np.asarray(distance, dtype=np.float64), selected[np.asarray(index, dtype=np.int64)]


def _rejections(
    batch: EpisodeBatch, report: DiagnosticReport, features: EpisodeFeatures, *, filtering: bool
) -> dict[int, str]:
    rejected = quality_filter(report) if filtering else {}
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


def _auto(n_clean: int, n_requested: int) -> tuple[str, str]:
    """The ``auto`` rule: strategy and reason from the budget and the clean episodes."""
    if n_clean == 0:
        return "diversity", (
            "auto: every episode fails the stage-1 quality filter, so it cannot be used; "
            "selected on diversity alone (review the audit before training)"
        )
    if n_requested <= n_clean:
        return "calibra", (
            f"auto: the budget ({n_requested}) fits in the {n_clean} episodes that pass the "
            "quality filter, so calibra (filter + diversity) is used"
        )
    return "calibra", (
        f"auto: the budget ({n_requested}) exceeds the {n_clean} episodes that pass the "
        f"quality filter; calibra is used and the coreset is capped at {n_clean} (use "
        "--strategy diversity to fill it with flagged episodes)"
    )


def _start(n: int, seed: int | None) -> int | None:
    return None if seed is None else int(np.random.default_rng(seed).integers(n))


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
    from calibra_engine.coreset import select

    rows = matrix[eligible]
    no_radius = np.full(n_select, np.nan)
    if strategy in DIVERSITY_STRATEGIES:
        permutation = select.select_order(
            rows, n_select=n_select, method=method, start=_start(rows.shape[0], seed)
        )
        return permutation.order, permutation.radius
    if strategy == "quality":
        return select.quality_order(quality_scores(report)[eligible], n_select=n_select), no_radius
    if strategy == "random":
        rng = 0 if seed is None else seed
        return select.random_order(rows.shape[0], n_select=n_select, rng=rng), no_radius
    if strategy == "herding":
        return select.herding_order(rows, n_select=n_select), no_radius
    if strategy == "facility-location":
        return select.facility_location_order(rows, n_select=n_select), no_radius
    from calibra_engine.coreset.influence import influence_weights, weighted_farthest_point_order

    weights = influence_weights(batch, report)[eligible]
    start = _start(rows.shape[0], seed)
    return weighted_farthest_point_order(rows, weights, n_select=n_select, start=start), no_radius


_DESCRIPTIONS = {
    "calibra": "stage-1 quality filter, then greedy farthest-point diversity",
    "diversity": "greedy farthest-point diversity, no quality filter",
    "quality": "stage-1 quality filter, then best quality score first",
    "random": "uniformly random order (seeded), no quality filter",
    "kcenter": "plain greedy k-center on trajectory features (no quality block, no filter)",
    "herding": "kernel herding (mean matching), no quality filter",
    "facility-location": "lazy-greedy facility location on a sparse kNN graph, no filter",
    "influence": "stage-1 filter, then farthest-point weighted by novelty, contact, entropy",
}


def plan_coreset(
    batch: EpisodeBatch,
    report: DiagnosticReport | None = None,
    *,
    strategy: str = "calibra",
    embeddings: NDArray | None = None,
    seed: int | None = None,
    method: str = "auto",
    keep: float | int | None = None,
    max_rank: int | None = None,
    pca_components: int | None = 16,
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

    Returns
    -------
    CoresetPlan

    Raises
    ------
    OptionError
        Unknown strategy or method, bad ``keep``/``max_rank``/embeddings, or no eligible
        episode (the message suggests ``--strategy diversity``).
    """
    if strategy not in STRATEGIES:
        raise OptionError(f"unknown strategy {strategy!r}; expected one of {', '.join(STRATEGIES)}")
    if method not in ("auto", "exact", "approx"):
        raise OptionError(f"expected method 'auto', 'exact' or 'approx'; found {method!r}")
    if report is None:
        from calibra_engine.audit import audit_batch

        report = audit_batch(batch, dataset_metrics=False)
    n_requested = n_for_keep(DEFAULT_KEEP if keep is None else keep, batch.n_episodes)
    features = episode_features(
        batch,
        None if strategy == "kcenter" else report,
        pca_components=pca_components,
        embeddings=embeddings,
    )
    reason = _DESCRIPTIONS.get(strategy, "")
    if strategy == "auto":
        clean = _rejections(batch, report, features, filtering=True)
        strategy, reason = _auto(batch.n_episodes - len(clean), n_requested)
    filtered = _rejections(batch, report, features, filtering=strategy in FILTERING_STRATEGIES)
    eligible = np.array([p for p in range(batch.n_episodes) if p not in filtered], dtype=np.int64)
    if eligible.size == 0:
        raise OptionError(
            _no_eligible_message(batch.n_episodes, strategy, strategy in FILTERING_STRATEGIES)
        )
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
