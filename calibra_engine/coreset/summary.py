"""What a coreset selection achieved: counts by rejection reason, k-center radius, coverage vs random."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

import numpy as np

from calibra_engine.coreset.marks import MANUAL_REASON
from calibra_engine.coreset.plan import CoresetPlan, Selection, nearest_selected

__all__ = ["CoresetSummary", "coreset_summary", "reason_kinds"]


@dataclass(frozen=True)
class CoresetSummary:
    """Summary numbers of one selection (distances in feature units).

    Attributes
    ----------
    n_episodes, n_requested, n_selected, n_filtered, n_not_selected : int
        ``n_filtered`` counts the filter's rejections, not the manual drops.
    n_manual_keep, n_manual_drop : int
        Episodes kept (within ``n_selected``) and dropped by hand.
    rejected_by_reason : dict of str to int
        ``"filtered: <flag kind>"`` (an episode counts once per rejecting kind),
        ``"filtered: non-finite features"``, ``"manual"`` and ``"not selected"``.
    kcenter_radius : float
        Max over eligible episodes of the distance to the nearest selected one.
    coverage_mean_distance : float
        Mean over every episode with finite features (filtered ones included) of the
        distance to the nearest selected episode.
    random_coverage_mean_distance : float
        The same for uniformly random selections of the same size from those episodes,
        averaged over ``n_random_draws`` seeded draws.
    coverage_vs_random : float
        ``coverage_mean_distance / random_coverage_mean_distance`` (below 1: better than
        random; NaN when the random coverage is 0).
    n_tail_starved : int
        Filtered episodes (finite features) farther from every selected episode than
        ``kcenter_radius``: regions of the data the quality filter leaves uncovered.
    """

    n_episodes: int
    n_requested: int
    n_selected: int
    n_filtered: int
    n_not_selected: int
    rejected_by_reason: dict[str, int]
    kcenter_radius: float
    coverage_mean_distance: float
    random_coverage_mean_distance: float
    coverage_vs_random: float
    n_tail_starved: int
    n_manual_keep: int = 0
    n_manual_drop: int = 0

    def to_dict(self) -> dict:
        """JSON form (NaN becomes None)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not np.isfinite(value):
                out[key] = None
        return out


def reason_kinds(reason: str) -> list[str]:
    """Flag kinds named in a rejection reason (``"FAIL: frozen_block (…); WARN: …"``)."""
    if reason.startswith("non-finite features"):
        return ["non-finite features"]
    if reason == MANUAL_REASON:
        return ["manual"]
    return [part.split(":", 1)[1].strip().split(" ", 1)[0] for part in reason.split("; ")]


def coreset_summary(
    plan: CoresetPlan, selection: Selection, *, n_random_draws: int = 5, seed: int = 0
) -> CoresetSummary:
    """Summarize ``selection`` of ``plan`` (see :class:`CoresetSummary`).

    Parameters
    ----------
    plan : CoresetPlan
    selection : Selection
    n_random_draws : int, default=5
    seed : int, default=0
        Seed of the random baseline draws.

    Returns
    -------
    CoresetSummary
    """
    counts: Counter[str] = Counter()
    for reason in selection.filtered.values():
        if reason == MANUAL_REASON:
            counts["manual"] += 1
            continue
        counts.update(f"filtered: {kind}" for kind in dict.fromkeys(reason_kinds(reason)))
    if selection.not_selected.size:
        counts["not selected"] = int(selection.not_selected.size)
    matrix = plan.features.matrix
    valid = np.flatnonzero(plan.features.valid)
    k = int(plan.features.valid[selection.selected].sum())  # the random baseline's size
    distance, _ = nearest_selected(matrix, selection.selected, valid)
    filtered = np.array(
        sorted(p for p, r in selection.filtered.items() if r != MANUAL_REASON), dtype=np.int64
    )
    kept_valid = filtered[plan.features.valid[filtered]] if filtered.size else filtered
    radius = float(selection.nearest_selected_distance.max(initial=0.0))
    tail, _ = nearest_selected(matrix, selection.selected, kept_valid)
    rng = np.random.default_rng(seed)
    random_means = [
        float(nearest_selected(matrix, rng.choice(valid, size=k, replace=False), valid)[0].mean())
        for _ in range(n_random_draws if k else 0)
    ] or [float("inf")]
    coverage, random_coverage = float(distance.mean()), float(np.mean(random_means))
    return CoresetSummary(
        n_episodes=plan.n_episodes,
        n_requested=selection.n_requested,
        n_selected=int(selection.selected.size),
        n_filtered=len(selection.filtered) - int(selection.manual_drop.size),
        n_not_selected=int(selection.not_selected.size),
        rejected_by_reason=dict(counts.most_common()),
        kcenter_radius=radius,
        coverage_mean_distance=coverage,
        random_coverage_mean_distance=random_coverage,
        coverage_vs_random=coverage / random_coverage if random_coverage > 0 else float("nan"),
        n_tail_starved=int((tail > radius).sum()),
        n_manual_keep=int(selection.manual_keep.size),
        n_manual_drop=int(selection.manual_drop.size),
    )
