"""Outcome predictor: transparent rubric, SQLite outcome store, kNN blend, NNLS calibration."""

from calibra_engine.predict.api import (
    Prediction,
    claim_confidences,
    predict_batch,
    predict_dataset,
    predict_policies,
    predict_report,
    record_outcome,
    record_prediction,
    resolve_weights,
)
from calibra_engine.predict.blend import Blend, Match, blend_outcomes
from calibra_engine.predict.calibrate import (
    Calibration,
    NotEnoughOutcomesError,
    calibrate_store,
    fit_weights,
)
from calibra_engine.predict.certify import Certification, certify_report, ratio_rule_problem
from calibra_engine.predict.predictions import RecordedPrediction, recorded_predictions
from calibra_engine.predict.rubric import Deduction, penalty_features, score_rubric
from calibra_engine.predict.store import Outcome, OutcomeStore, OutcomeStoreError

__all__ = [
    "Blend",
    "Calibration",
    "Certification",
    "Deduction",
    "Match",
    "NotEnoughOutcomesError",
    "Outcome",
    "OutcomeStore",
    "OutcomeStoreError",
    "Prediction",
    "RecordedPrediction",
    "blend_outcomes",
    "calibrate_store",
    "certify_report",
    "claim_confidences",
    "fit_weights",
    "penalty_features",
    "predict_batch",
    "predict_dataset",
    "predict_policies",
    "predict_report",
    "ratio_rule_problem",
    "record_outcome",
    "record_prediction",
    "recorded_predictions",
    "resolve_weights",
    "score_rubric",
]
