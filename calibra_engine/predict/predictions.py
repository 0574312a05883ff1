"""Recorded predictions: what ``calibra predict --record`` stored, before any outcome was known.

Step 1 of the loop: a prediction is stored with the dataset's data fingerprint, the policy,
the score (and the rubric's heuristic score), the rubric version and the diagnostic
fingerprint. When the observed outcome is recorded later (``--record-outcome``), it is stored
next to the score of the latest prediction recorded for the same data and policy, so
``calibra outcomes list`` shows how wrong the prediction made *before* training was.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from calibra_engine.errors import OptionError
from calibra_engine.predict.store import POLICIES, OutcomeStore

__all__ = [
    "RecordedPrediction",
    "latest_prediction",
    "record_prediction",
    "recorded_predictions",
]

_COLUMNS = (
    "id, recorded_at, policy, dataset_class, dataset_path, data_fingerprint, score, "
    "heuristic_score, rubric_version, fingerprint_json, features_json, calibra_version, note"
)


@dataclass(frozen=True)
class RecordedPrediction:
    """One stored prediction (scores in 0..100)."""

    policy: str | None
    score: float
    heuristic_score: float
    rubric_version: str
    fingerprint: Mapping[str, float]
    features: Mapping[str, float]
    dataset_class: str = "real"
    dataset_path: str = ""
    data_fingerprint: str = ""
    calibra_version: str = ""
    note: str = ""
    recorded_at: str = ""
    id: int | None = field(default=None, compare=False)


def _row(prediction: RecordedPrediction, now: str) -> tuple[Any, ...]:
    if prediction.policy is not None and prediction.policy not in POLICIES:
        raise OptionError(f"policy must be one of {', '.join(POLICIES)}; got '{prediction.policy}'")
    for name in ("score", "heuristic_score"):
        value = getattr(prediction, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise OptionError(f"prediction '{name}' must be a finite number; got {value!r}")
    return (
        prediction.recorded_at or now,
        prediction.policy,
        prediction.dataset_class,
        prediction.dataset_path,
        prediction.data_fingerprint,
        float(prediction.score),
        float(prediction.heuristic_score),
        prediction.rubric_version,
        json.dumps(dict(prediction.fingerprint), sort_keys=True),
        json.dumps(dict(prediction.features), sort_keys=True),
        prediction.calibra_version,
        prediction.note,
    )


def _from_row(row: tuple[Any, ...]) -> RecordedPrediction:
    (id_, at, policy, cls, path, data_fp, score, heuristic, rubric, fp, feat, version, note) = row
    return RecordedPrediction(
        policy=policy,
        score=float(score),
        heuristic_score=float(heuristic),
        rubric_version=rubric,
        fingerprint=json.loads(fp),
        features=json.loads(feat),
        dataset_class=cls,
        dataset_path=path,
        data_fingerprint=data_fp,
        calibra_version=version,
        note=note,
        recorded_at=at,
        id=int(id_),
    )


def record_prediction(store: OutcomeStore, prediction: RecordedPrediction) -> int:
    """Store ``prediction`` (one transaction); returns its row id.

    Raises
    ------
    OptionError
        Unknown policy or a non-finite score.
    OutcomeStoreError
        The store cannot be created or written.
    """
    from calibra_engine.predict.store import _now

    row = _row(prediction, _now())
    with store._connect(write=True) as connection:
        cursor = connection.execute(
            f"INSERT INTO predictions ({_COLUMNS.removeprefix('id, ')}) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            row,
        )
        return int(cursor.lastrowid)


def _select(store: OutcomeStore, where: str, params: tuple[Any, ...]) -> list[RecordedPrediction]:
    if not store.exists:
        return []
    with store._connect(write=False) as connection:
        names = {r[0] for r in connection.execute("SELECT name FROM sqlite_master")}
        if "predictions" not in names:  # a store written before predictions were recorded
            return []
        rows = connection.execute(
            f"SELECT {_COLUMNS} FROM predictions {where} ORDER BY id", params
        ).fetchall()
    return [_from_row(r) for r in rows]


def recorded_predictions(
    store: OutcomeStore, *, policy: str | None = None
) -> list[RecordedPrediction]:
    """Every stored prediction (oldest first), optionally of one policy; [] without a store."""
    if policy is None:
        return _select(store, "", ())
    return _select(store, "WHERE policy = ?", (policy,))


def latest_prediction(
    store: OutcomeStore, *, data_fingerprint: str, policy: str | None
) -> RecordedPrediction | None:
    """The most recent prediction recorded for the same data (sha256) and policy, or None."""
    if not data_fingerprint:
        return None
    if policy is None:
        found = _select(store, "WHERE data_fingerprint = ? AND policy IS NULL", (data_fingerprint,))
    else:
        found = _select(
            store, "WHERE data_fingerprint = ? AND policy = ?", (data_fingerprint, policy)
        )
    return found[-1] if found else None
