"""Blend the heuristic score with the outcomes of the most similar recorded datasets (kNN).

Distance between fingerprints ``q`` and ``x`` (same feature names, ``m`` of them) is the
normalized RMS difference ``d = sqrt(mean_j ((x_j - q_j) / s_j)^2)`` with ``s_j`` the
standard deviation of feature ``j`` over the candidate outcomes, floored at
``SCALE_FLOOR`` (0.05: five percentage points of flagged episodes) so a feature that never
varies does not turn noise into distance. The ``k`` nearest outcomes give an
inverse-distance-weighted mean success ``sum(y_i / (d_i + EPS)) / sum(1 / (d_i + EPS))``.
The empirical weight grows with the number and closeness of the matches,
``alpha = min(MAX_EMPIRICAL_WEIGHT, WEIGHT_PER_MATCH * sum(exp(-d_i)))``: four exact
matches reach the 60% cap; one match at distance 1 gives 5.5%.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from calibra_engine.errors import OptionError
from calibra_engine.predict.store import Outcome

__all__ = [
    "EPS",
    "MAX_EMPIRICAL_WEIGHT",
    "SCALE_FLOOR",
    "WEIGHT_PER_MATCH",
    "Blend",
    "Match",
    "blend_outcomes",
]

SCALE_FLOOR = 0.05
EPS = 0.05
MAX_EMPIRICAL_WEIGHT = 0.6
WEIGHT_PER_MATCH = 0.15


@dataclass(frozen=True)
class Match:
    """One recorded outcome used in the blend."""

    outcome_id: int | None
    success: float
    distance: float
    weight: float
    policy: str | None
    note: str
    dataset_path: str

    def to_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "outcome_id": self.outcome_id,
            "success": self.success,
            "distance": self.distance,
            "weight": self.weight,
            "policy": self.policy,
            "note": self.note,
            "dataset_path": self.dataset_path,
        }


@dataclass(frozen=True)
class Blend:
    """Heuristic and empirical scores and how they were mixed (scores in 0..100)."""

    heuristic_score: float
    empirical_score: float | None
    empirical_weight: float
    score: float
    matches: tuple[Match, ...]

    def to_dict(self) -> dict[str, object]:
        """JSON form."""
        return {
            "heuristic_score": self.heuristic_score,
            "empirical_score": self.empirical_score,
            "empirical_weight": self.empirical_weight,
            "score": self.score,
            "matches": [m.to_dict() for m in self.matches],
        }


def _distances(query: Mapping[str, float], candidates: Sequence[Outcome]) -> np.ndarray:
    names = sorted(query)
    q = np.array([query[n] for n in names], dtype=np.float64)
    x = np.array([[o.fingerprint[n] for n in names] for o in candidates], dtype=np.float64)
    scale = np.maximum(x.std(axis=0), SCALE_FLOOR)
    return np.sqrt(np.mean(((x - q) / scale) ** 2, axis=1))


def blend_outcomes(
    heuristic_score: float,
    fingerprint: Mapping[str, float],
    outcomes: Sequence[Outcome],
    *,
    k: int = 5,
) -> Blend:
    """Blend ``heuristic_score`` with the ``k`` nearest recorded outcomes.

    Parameters
    ----------
    heuristic_score : float
        Rubric score in [0, 100].
    fingerprint : mapping of str to float
        The query dataset's diagnostic fingerprint.
    outcomes : sequence of Outcome
        Candidates; those whose fingerprint lacks one of the query's features (recorded
        under another claim set) are ignored.
    k : int, default=5

    Returns
    -------
    Blend
        ``empirical_weight`` 0 and no matches when no candidate fits.

    Raises
    ------
    OptionError
        ``k`` < 1.
    """
    if k < 1:
        raise OptionError(f"k must be at least 1; got {k}")
    usable = [o for o in outcomes if all(n in o.fingerprint for n in fingerprint)]
    if not usable or not fingerprint:
        return Blend(heuristic_score, None, 0.0, heuristic_score, ())
    distance = _distances(fingerprint, usable)
    order = np.argsort(distance, kind="stable")[:k]
    inverse = 1.0 / (distance[order] + EPS)
    weights = inverse / inverse.sum()
    success = np.array([usable[i].success for i in order])
    empirical_score = 100.0 * float(weights @ success)
    alpha = min(MAX_EMPIRICAL_WEIGHT, WEIGHT_PER_MATCH * float(np.exp(-distance[order]).sum()))
    score = (1.0 - alpha) * heuristic_score + alpha * empirical_score
    matches = tuple(
        Match(
            usable[i].id,
            usable[i].success,
            float(distance[i]),
            float(w),
            usable[i].policy,
            usable[i].note,
            usable[i].dataset_path,
        )
        for i, w in zip(order.tolist(), weights.tolist(), strict=True)
    )
    return Blend(heuristic_score, empirical_score, alpha, score, matches)
