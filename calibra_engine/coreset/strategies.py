"""The coreset strategy registry: name, one-line description, filter flag and rank function.

A new strategy is one :func:`register` call here (plus its kernel, e.g. in
``coreset/select.py``, and a line in ``docs/prune.md``): the CLI's ``--strategy`` choices,
the inspector's dropdown, :func:`calibra_engine.coreset.plan.plan_coreset` and the
descriptions all read :data:`REGISTRY`. Importing this module is cheap (no NumPy kernels,
no SciPy): the rank functions import their kernels when called, so the CLI can read the
names at start-up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "AUTO",
    "DIVERSITY_STRATEGIES",
    "FILTERING_STRATEGIES",
    "REGISTRY",
    "STRATEGIES",
    "RankInput",
    "Strategy",
    "auto_strategy",
    "register",
]

AUTO = "auto"


@dataclass(frozen=True)
class RankInput:
    """What a rank function sees.

    Attributes
    ----------
    batch : EpisodeBatch
    report : DiagnosticReport
    rows : ndarray of float64, shape (m, d)
        Feature rows of the eligible episodes (finite), in position order.
    eligible : ndarray of int64, shape (m,)
        Their episode positions.
    n_select : int
        Ranks wanted (1 ≤ ``n_select`` ≤ m).
    seed : int or None
        None: deterministic; an int: seeded randomness (start point, random order).
    method : {"auto", "exact", "approx"}
        Greedy permutation kernel choice.
    """

    batch: Any
    report: Any
    rows: Any
    eligible: Any
    n_select: int
    seed: int | None
    method: str


RankFn = Callable[[RankInput], tuple[Any, Any]]


@dataclass(frozen=True)
class Strategy:
    """One registered strategy.

    Attributes
    ----------
    name : str
        The ``--strategy`` value.
    description : str
        One line (the plan's ``strategy_reason``).
    filtering : bool
        The stage-1 quality filter drops episodes before ranking.
    rank : callable (RankInput) -> (order, radius)
        ``order``: int64 (n_select,) indices into ``rows``; ``radius``: float64 (n_select,)
        k-center covering radius after each pick, NaN when not a farthest-point order.
    features_use_report : bool
        Features include the audit's quality block (False: trajectory features only).
    """

    name: str
    description: str
    filtering: bool
    rank: RankFn
    features_use_report: bool = True


REGISTRY: dict[str, Strategy] = {}


def register(strategy: Strategy) -> Strategy:
    """Add ``strategy`` to :data:`REGISTRY` (its position is its place in ``--help``)."""
    if strategy.name in REGISTRY or strategy.name == AUTO:
        raise ValueError(f"strategy {strategy.name!r} is registered already")
    REGISTRY[strategy.name] = strategy
    return strategy


def auto_strategy(n_clean: int, n_requested: int) -> tuple[str, str]:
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
    """Start row of a farthest-point order: None (most central) or drawn from ``seed``."""
    if seed is None:
        return None
    import numpy as np

    return int(np.random.default_rng(seed).integers(n))


def _no_radius(n: int) -> Any:
    import numpy as np

    return np.full(n, np.nan)


def _farthest_point(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset import select

    permutation = select.select_order(
        data.rows,
        n_select=data.n_select,
        method=data.method,
        start=_start(len(data.rows), data.seed),
    )
    return permutation.order, permutation.radius


def _quality(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset import select
    from calibra_engine.coreset.quality import quality_scores

    scores = quality_scores(data.report)[data.eligible]
    return select.quality_order(scores, n_select=data.n_select), _no_radius(data.n_select)


def _random(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset import select

    rng = 0 if data.seed is None else data.seed
    order = select.random_order(len(data.rows), n_select=data.n_select, rng=rng)
    return order, _no_radius(data.n_select)


def _herding(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset import select

    return select.herding_order(data.rows, n_select=data.n_select), _no_radius(data.n_select)


def _facility_location(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset import select

    order = select.facility_location_order(data.rows, n_select=data.n_select)
    return order, _no_radius(data.n_select)


def _influence(data: RankInput) -> tuple[Any, Any]:
    from calibra_engine.coreset.influence import influence_weights, weighted_farthest_point_order

    weights = influence_weights(data.batch, data.report)[data.eligible]
    start = _start(len(data.rows), data.seed)
    order = weighted_farthest_point_order(data.rows, weights, n_select=data.n_select, start=start)
    return order, _no_radius(data.n_select)


register(
    Strategy(
        "calibra", "stage-1 quality filter, then greedy farthest-point diversity", True,
        _farthest_point,
    )
)  # fmt: skip
register(
    Strategy(
        "diversity", "greedy farthest-point diversity, no quality filter", False, _farthest_point
    )
)
register(
    Strategy("quality", "stage-1 quality filter, then best quality score first", True, _quality)
)
register(Strategy("random", "uniformly random order (seeded), no quality filter", False, _random))
register(
    Strategy(
        "kcenter", "plain greedy k-center on trajectory features (no quality block, no filter)",
        False, _farthest_point, features_use_report=False,
    )
)  # fmt: skip
register(Strategy("herding", "kernel herding (mean matching), no quality filter", False, _herding))
register(
    Strategy(
        "facility-location", "lazy-greedy facility location on a sparse kNN graph, no filter",
        False, _facility_location,
    )
)  # fmt: skip
register(
    Strategy(
        "influence", "stage-1 filter, then farthest-point weighted by novelty, contact, entropy",
        True, _influence,
    )
)  # fmt: skip

STRATEGIES = (*REGISTRY, AUTO)
# strategies that drop episodes with the stage-1 quality filter before ranking
FILTERING_STRATEGIES = frozenset(name for name, s in REGISTRY.items() if s.filtering)
# strategies whose order is greedy farthest-point (a k-center radius per pick)
DIVERSITY_STRATEGIES = frozenset(name for name, s in REGISTRY.items() if s.rank is _farthest_point)
