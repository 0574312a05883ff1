"""Refit the rubric's penalty weights from recorded outcomes by non-negative least squares.

Model: ``100 * (1 - success_i) ~= sum_c w[c] * x[i, c]`` with ``x`` the penalty features
stored with each outcome (rubric.py) and ``w >= 0`` (a fault never raises the score).
A feature that is zero in every outcome carries no information: its claim keeps the
default weight rather than being fitted to zero. Error is the mean absolute error in
score points, held out in both cases: the default weights are fitted to nothing, so their
error on every outcome is already out-of-sample ("before"); the refit is scored
leave-one-out, each outcome predicted by weights fitted on the others ("after"). The
predictions recorded before training (``predict --record``) get their own error too: what
the loop actually predicted, blend included.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.claims import ClaimSet
from calibra_engine.errors import CalibraError
from calibra_engine.predict.rubric import check_policy, default_weights
from calibra_engine.predict.store import Outcome, OutcomeStore, WeightSet

__all__ = [
    "MIN_OUTCOMES",
    "Calibration",
    "NotEnoughOutcomesError",
    "calibrate_store",
    "fit_weights",
]

MIN_OUTCOMES = 10


class NotEnoughOutcomesError(CalibraError):
    """Fewer recorded outcomes than calibration needs."""


@dataclass(frozen=True)
class Calibration:
    """Refitted weights and their leave-one-out error (score points)."""

    policy: str
    weights: Mapping[str, float]
    n_outcomes: int
    loo_mae_before: float
    loo_mae_after: float
    fitted: tuple[str, ...]
    recorded_mae: float | None = None
    n_recorded: int = 0


def _scores(features: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.clip(100.0 - features @ weights, 0.0, 100.0)


def _nnls(features: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.optimize import nnls

    weights, _ = nnls(features, target)
    return weights


def _loo_mae(features: NDArray[np.float64], target_score: NDArray[np.float64]) -> float:
    n = features.shape[0]
    errors = np.empty(n)
    keep = np.ones(n, dtype=bool)
    for i in range(n):  # n is the number of outcomes (tens), not steps
        keep[i] = False
        weights = _nnls(features[keep], 100.0 - target_score[keep])
        errors[i] = abs(_scores(features[i : i + 1], weights)[0] - target_score[i])
        keep[i] = True
    return float(errors.mean())


def fit_weights(
    outcomes: Sequence[Outcome],
    default: Mapping[str, float],
    *,
    policy: str,
) -> Calibration:
    """Refit penalty weights for ``policy`` from its recorded outcomes.

    Parameters
    ----------
    outcomes : sequence of Outcome
        Outcomes recorded for ``policy`` (their ``features`` hold the penalty features).
    default : mapping of claim id to float
        Current default weights (from the claim files).
    policy : str

    Returns
    -------
    Calibration

    Raises
    ------
    NotEnoughOutcomesError
        Fewer than ``MIN_OUTCOMES`` outcomes.
    """
    if len(outcomes) < MIN_OUTCOMES:
        raise NotEnoughOutcomesError(
            f"calibrate needs at least {MIN_OUTCOMES} recorded outcomes for policy '{policy}'; "
            f"the store has {len(outcomes)}. Record more with "
            f"'calibra predict DATASET --policy {policy} --record-outcome SUCCESS'"
        )
    names = sorted(default)
    features = np.array([[o.features.get(n, 0.0) for n in names] for o in outcomes])
    target_score = 100.0 * np.array([o.success for o in outcomes])
    w0 = np.array([default[n] for n in names])
    before = float(np.abs(_scores(features, w0) - target_score).mean())
    informative = np.any(features != 0, axis=0)
    weights = w0.copy()
    after = before
    if informative.any():
        live = features[:, informative]
        weights[informative] = _nnls(live, 100.0 - target_score)
        after = _loo_mae(live, target_score)
    recorded = [abs(o.error) for o in outcomes if o.error is not None]
    return Calibration(
        policy=policy,
        weights={n: float(w) for n, w in zip(names, weights, strict=True)},
        n_outcomes=len(outcomes),
        loo_mae_before=before,
        loo_mae_after=after,
        fitted=tuple(n for n, live in zip(names, informative, strict=True) if live),
        recorded_mae=float(np.mean(recorded)) if recorded else None,
        n_recorded=len(recorded),
    )


def calibrate_store(
    store: OutcomeStore, claims: ClaimSet, *, policy: str
) -> tuple[Calibration, WeightSet]:
    """Refit ``policy``'s weights from the store and save them as a new version.

    Raises
    ------
    OptionError
        Unknown policy.
    NotEnoughOutcomesError
        Fewer than ``MIN_OUTCOMES`` outcomes recorded for ``policy``.
    OutcomeStoreError
        The store cannot be read or written.
    """
    check_policy(policy)
    calibration = fit_weights(
        store.outcomes(policy=policy), default_weights(claims, policy), policy=policy
    )
    saved = store.save_weights(
        policy,
        calibration.weights,
        n_outcomes=calibration.n_outcomes,
        loo_mae_before=calibration.loo_mae_before,
        loo_mae_after=calibration.loo_mae_after,
    )
    return calibration, saved
