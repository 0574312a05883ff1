"""The predictor's one code path: audit → rubric → kNN blend, shared by the CLI and the API."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.claims.evidence import claim_confidences
from calibra_engine.errors import OptionError
from calibra_engine.predict.blend import Blend, blend_outcomes
from calibra_engine.predict.fingerprint import diagnostic_fingerprint
from calibra_engine.predict.rubric import (
    Deduction,
    check_policy,
    penalty_features,
    rubric_version,
    score_rubric,
)
from calibra_engine.predict.store import Outcome, OutcomeStore

if TYPE_CHECKING:
    from calibra_engine.batch import EpisodeBatch
    from calibra_engine.reports import DiagnosticReport

__all__ = [
    "Prediction",
    "audit_for_prediction",
    "claim_confidences",
    "predict_batch",
    "predict_dataset",
    "predict_policies",
    "predict_report",
    "record_outcome",
    "record_prediction",
    "resolve_weights",
]


@dataclass(frozen=True)
class Prediction:
    """Predicted training success (0..100) of one dataset for one policy family."""

    policy: str | None
    dataset_class: str
    score: float
    heuristic_score: float
    deductions: tuple[Deduction, ...]
    blend: Blend
    weights_source: str
    fingerprint: dict[str, float]
    features: dict[str, float]
    dataset_path: str = ""
    data_fingerprint: str = ""
    rubric_version: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON form (what ``calibra predict --json`` prints)."""
        return {
            "policy": self.policy,
            "rubric_version": self.rubric_version,
            "data_fingerprint": self.data_fingerprint,
            "dataset_class": self.dataset_class,
            "dataset_path": self.dataset_path,
            "score": self.score,
            "heuristic_score": self.heuristic_score,
            "weights": self.weights_source,
            "deductions": [d.to_dict() for d in self.deductions],
            "blend": self.blend.to_dict(),
            "fingerprint": self.fingerprint,
        }


def resolve_weights(
    store: OutcomeStore, policy: str | None, spec: str | int = "latest"
) -> tuple[dict[str, float] | None, str]:
    """Calibrated weights to use and a label: ``default``, ``latest`` or a version number.

    ``latest`` falls back to the claim files' defaults when ``policy`` has no calibrated
    weights (label ``default``).

    Raises
    ------
    OptionError
        ``spec`` is not default/latest/an integer, or names a version of another policy
        or one that does not exist.
    """
    if spec == "default" or policy is None:
        return None, "default"
    if spec == "latest":
        sets = store.weight_sets(policy=policy)
        return (dict(sets[-1].weights), f"v{sets[-1].version}") if sets else (None, "default")
    try:
        version = int(spec)
    except (TypeError, ValueError) as err:
        raise OptionError(f"--weights must be default, latest or a version; got {spec!r}") from err
    for weight_set in store.weight_sets():
        if weight_set.version == version:
            if weight_set.policy != policy:
                raise OptionError(
                    f"weights v{version} were calibrated for '{weight_set.policy}', not '{policy}'"
                )
            return dict(weight_set.weights), f"v{version}"
    known = ", ".join(f"v{s.version} ({s.policy})" for s in store.weight_sets()) or "none"
    raise OptionError(f"no calibrated weights version {version}; stored: {known}")


def predict_report(
    report: DiagnosticReport,
    *,
    policy: str | None,
    dataset_class: str = "real",
    claims: ClaimSet | None = None,
    confidences: dict[str, str] | None = None,
    store: OutcomeStore | None = None,
    weights: str | int = "latest",
    k: int = 5,
) -> Prediction:
    """Predict training success for ``policy`` from an audit report.

    Parameters
    ----------
    report : DiagnosticReport
        Audit of the dataset (made with ``claims``).
    policy : {"act", "diffusion", "bc-mlp", "vla"} or None
    dataset_class : {"real", "sim", "scripted"}, default="real"
    claims : ClaimSet, optional
        Defaults to the registry.
    confidences : mapping, optional
        Claim confidences; recomputed from the profiles when None.
    store : OutcomeStore, optional
        Defaults to ``$CALIBRA_HOME/outcomes.sqlite`` (never created by predicting).
    weights : "default", "latest" or int, default="latest"
    k : int, default=5
        Nearest recorded outcomes blended in.

    Raises
    ------
    OptionError
        Unknown policy, dataset class or weights version.
    """
    check_policy(policy, dataset_class)
    claims = load_claims() if claims is None else claims
    store = OutcomeStore() if store is None else store
    confidences = claim_confidences(claims) if confidences is None else confidences
    calibrated, source = resolve_weights(store, policy, weights)
    heuristic, deductions = score_rubric(
        report,
        claims,
        policy=policy,
        dataset_class=dataset_class,
        weights=calibrated,
        confidences=confidences,
    )
    fingerprint = diagnostic_fingerprint(report, claims)
    candidates = [o for o in store.outcomes() if o.policy in (policy, None)]
    blend = blend_outcomes(heuristic, fingerprint, candidates, k=k)
    features = penalty_features(report, claims, policy=policy, dataset_class=dataset_class)
    return Prediction(
        policy=policy,
        dataset_class=dataset_class,
        score=blend.score,
        heuristic_score=heuristic,
        deductions=deductions,
        blend=blend,
        weights_source=source,
        fingerprint=fingerprint,
        features=features,
        dataset_path=str(report.dataset.get("path", "")),
        rubric_version=rubric_version(claims, source),
    )


def audit_for_prediction(batch: EpisodeBatch, claims: ClaimSet) -> DiagnosticReport:
    """The audit the predictor scores (per-episode flags only; no bootstrap needed)."""
    from calibra_engine.audit import audit_batch

    return audit_batch(batch, claims=claims, dataset_metrics=False)


def predict_policies(
    batch: EpisodeBatch, *, policies: Sequence[str | None], **options: Any
) -> list[Prediction]:
    """Audit ``batch`` once and predict for each of ``policies``.

    ``options`` as in :func:`predict_report`; this is what ``calibra predict`` runs.
    """
    from dataclasses import replace

    from calibra_engine.claims.profiles import data_fingerprint

    claims = options.pop("claims", None) or load_claims()
    if options.get("confidences") is None:
        options["confidences"] = claim_confidences(claims)
    report = audit_for_prediction(batch, claims)
    fingerprint = data_fingerprint(batch)
    return [
        replace(
            predict_report(report, policy=policy, claims=claims, **options),
            data_fingerprint=fingerprint,
        )
        for policy in policies
    ]


def predict_batch(batch: EpisodeBatch, *, policy: str | None, **options: Any) -> Prediction:
    """Audit ``batch`` and predict for one policy (``options`` as in :func:`predict_report`)."""
    return predict_policies(batch, policies=[policy], **options)[0]


def predict_dataset(
    path: str | Path,
    *,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> Prediction:
    """Load the dataset at ``path`` and predict; what ``calibra predict`` runs.

    ``options`` go to :func:`predict_batch` (``policy`` is required).
    """
    from calibra_engine.formats import load_dataset

    batch = load_dataset(
        path, format=format, action_key=action_key, state_key=state_key, progress=progress
    )
    return predict_batch(batch, **options)


def record_prediction(prediction: Prediction, *, store: OutcomeStore, note: str = "") -> int:
    """Store ``prediction`` (score, fingerprint, policy, rubric version); returns its row id.

    Raises
    ------
    OutcomeStoreError
        The store cannot be written (nothing is half-written).
    """
    from calibra_engine import __version__
    from calibra_engine.predict.predictions import RecordedPrediction
    from calibra_engine.predict.predictions import record_prediction as store_prediction

    return store_prediction(
        store,
        RecordedPrediction(
            policy=prediction.policy,
            score=prediction.score,
            heuristic_score=prediction.heuristic_score,
            rubric_version=prediction.rubric_version,
            fingerprint=prediction.fingerprint,
            features=prediction.features,
            dataset_class=prediction.dataset_class,
            dataset_path=prediction.dataset_path,
            data_fingerprint=prediction.data_fingerprint,
            calibra_version=__version__,
            note=note,
        ),
    )


def record_outcome(
    prediction: Prediction, success: float, *, store: OutcomeStore, note: str = ""
) -> Outcome:
    """Store the observed ``success`` (in [0, 1]) next to the predicted score.

    The predicted score is that of the latest prediction recorded (``--record``) for the
    same data and policy, made before the outcome was known; without one, ``prediction``'s
    own score. Fingerprint and rubric features are ``prediction``'s (what calibrate fits on).

    Returns
    -------
    Outcome
        As stored, with its row id (``prediction_id`` names the recorded prediction used).

    Raises
    ------
    OptionError
        ``success`` outside [0, 1].
    OutcomeStoreError
        The store cannot be written (nothing is half-written).
    """
    from dataclasses import replace

    from calibra_engine import __version__
    from calibra_engine.predict.predictions import latest_prediction

    earlier = latest_prediction(
        store, data_fingerprint=prediction.data_fingerprint, policy=prediction.policy
    )
    source = prediction if earlier is None else earlier
    outcome = Outcome(
        success=success,
        fingerprint=prediction.fingerprint,
        features=prediction.features,
        policy=prediction.policy,
        note=note,
        dataset_path=prediction.dataset_path,
        data_fingerprint=prediction.data_fingerprint,
        calibra_version=__version__,
        predicted_score=source.score,
        heuristic_score=source.heuristic_score,
        rubric_version=source.rubric_version,
        prediction_id=None if earlier is None else earlier.id,
    )
    return replace(outcome, id=store.record(outcome))
