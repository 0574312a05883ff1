"""Outcome store: observed training success per dataset fingerprint, in SQLite (WAL mode).

The store lives at ``$CALIBRA_HOME/outcomes.sqlite`` (default ``~/.calibra``). Every write is
one ``BEGIN IMMEDIATE`` transaction on a WAL-mode database with a busy timeout, so several
processes may record outcomes at once and a failed write leaves nothing half-written.
Reading never creates the store.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from calibra_engine.errors import CalibraError, OptionError
from calibra_engine.predict._schema import SCHEMA, migrate, outcome_columns

__all__ = [
    "POLICIES",
    "Outcome",
    "OutcomeStore",
    "OutcomeStoreError",
    "WeightSet",
    "calibra_home",
    "validate_success",
]

POLICIES = ("act", "diffusion", "bc-mlp", "vla")
_BUSY_TIMEOUT_S = 30.0


class OutcomeStoreError(CalibraError):
    """The outcome store cannot be created, read or written."""


def calibra_home() -> Path:
    """``$CALIBRA_HOME`` or ``~/.calibra``."""
    return Path(os.environ.get("CALIBRA_HOME") or Path.home() / ".calibra")


def validate_success(success: float) -> float:
    """``success`` as a float in [0, 1].

    Raises
    ------
    OptionError
        Not a finite number in [0, 1] (a percentage such as 82 is a typical mistake).
    """
    try:
        value = float(success)
    except (TypeError, ValueError) as err:
        raise OptionError(f"outcome must be a number in [0, 1]; got {success!r}") from err
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        hint = " (give a fraction: 0.82 for 82%)" if 1 < value <= 100 else ""
        raise OptionError(f"outcome must be a success rate in [0, 1]; got {success}{hint}")
    return value


@dataclass(frozen=True)
class Outcome:
    """One observed training outcome with the diagnostic fingerprint of its dataset.

    ``fingerprint`` maps feature names to values (see ``predict.fingerprint``); ``features``
    are the rubric's penalty features for ``policy`` (what ``calibrate`` fits on).
    """

    success: float
    fingerprint: Mapping[str, float]
    features: Mapping[str, float]
    policy: str | None = None
    note: str = ""
    dataset_path: str = ""
    data_fingerprint: str = ""
    calibra_version: str = ""
    recorded_at: str = ""
    id: int | None = field(default=None, compare=False)
    predicted_score: float | None = None
    heuristic_score: float | None = None
    rubric_version: str = ""
    prediction_id: int | None = field(default=None, compare=False)

    @property
    def error(self) -> float | None:
        """Predicted minus observed, in score points (None without a predicted score)."""
        if self.predicted_score is None:
            return None
        return self.predicted_score - 100.0 * self.success

    def to_json_dict(self) -> dict[str, Any]:
        """The JSONL export form (without the store's row ids)."""
        document = asdict(self)
        document.pop("id")
        document.pop("prediction_id")
        document["fingerprint"] = dict(self.fingerprint)
        document["features"] = dict(self.features)
        return document


@dataclass(frozen=True)
class WeightSet:
    """A versioned set of calibrated penalty weights for one policy."""

    version: int
    policy: str
    weights: Mapping[str, float]
    n_outcomes: int
    created_at: str
    loo_mae_before: float | None = None
    loo_mae_after: float | None = None


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _row_to_outcome(row: Sequence[Any]) -> Outcome:
    (id_, recorded_at, policy, success, note, path, data_fp, fp_json, feat_json, version) = row[:10]
    predicted, heuristic, rubric, prediction_id = (tuple(row[10:]) + (None,) * 4)[:4]
    return Outcome(
        success=float(success),
        fingerprint=json.loads(fp_json),
        features=json.loads(feat_json),
        policy=policy,
        note=note,
        dataset_path=path,
        data_fingerprint=data_fp,
        calibra_version=version,
        recorded_at=recorded_at,
        id=int(id_),
        predicted_score=None if predicted is None else float(predicted),
        heuristic_score=None if heuristic is None else float(heuristic),
        rubric_version=rubric or "",
        prediction_id=None if prediction_id is None else int(prediction_id),
    )


class OutcomeStore:
    """The SQLite outcome store at ``path`` (default ``$CALIBRA_HOME/outcomes.sqlite``).

    Parameters
    ----------
    path : path, optional
    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else calibra_home() / "outcomes.sqlite"

    @property
    def exists(self) -> bool:
        """True when the database file exists."""
        return self.path.is_file()

    def _corrupt(self, err: sqlite3.DatabaseError) -> OutcomeStoreError:
        return OutcomeStoreError(
            f"the outcome store {self.path} is not a readable SQLite database ({err}); "
            f"nothing was changed. Save what is readable with "
            f"'calibra outcomes export FILE.jsonl --salvage', then move the file aside"
        )

    def _create_parent(self) -> None:
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutcomeStoreError(
                f"cannot create the outcome store directory {parent}: {err.strerror}; "
                f"set CALIBRA_HOME to a writable directory"
            ) from err
        if not os.access(parent, os.W_OK):
            raise OutcomeStoreError(
                f"the outcome store directory {parent} is not writable; "
                f"set CALIBRA_HOME to a writable directory"
            )

    @contextmanager
    def _connect(self, *, write: bool) -> Iterator[sqlite3.Connection]:
        if write:
            self._create_parent()
        try:
            connection = sqlite3.connect(self.path, timeout=_BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.OperationalError as err:
            raise OutcomeStoreError(f"cannot open the outcome store {self.path}: {err}") from err
        try:
            if write:
                connection.execute("PRAGMA journal_mode=WAL")
                connection.execute("BEGIN IMMEDIATE")
                for statement in SCHEMA.split(";"):
                    if statement.strip():
                        connection.execute(statement)
                migrate(connection)
            yield connection
            if write:
                connection.execute("COMMIT")
        except sqlite3.DatabaseError as err:
            if connection.in_transaction:
                connection.execute("ROLLBACK")
            if isinstance(err, sqlite3.OperationalError) and "locked" in str(err):
                raise OutcomeStoreError(f"the outcome store {self.path} is busy: {err}") from err
            raise self._corrupt(err) from err
        except BaseException:
            if connection.in_transaction:
                connection.execute("ROLLBACK")
            raise
        finally:
            connection.close()

    def _has_tables(self, connection: sqlite3.Connection) -> bool:
        names = {r[0] for r in connection.execute("SELECT name FROM sqlite_master")}
        return {"outcomes", "weights"} <= names

    def record(self, outcome: Outcome) -> int:
        """Store one outcome; returns its row id.

        Raises
        ------
        OptionError
            Success outside [0, 1] or an unknown policy.
        OutcomeStoreError
            The store cannot be created or written.
        """
        return self.record_many([outcome])[0]

    def record_many(self, outcomes: Sequence[Outcome]) -> list[int]:
        """Store several outcomes in one transaction (all or nothing); returns row ids."""
        rows = [_outcome_row(o) for o in outcomes]
        with self._connect(write=True) as connection:
            ids = []
            for row in rows:
                cursor = connection.execute(
                    "INSERT INTO outcomes (recorded_at, policy, success, note, dataset_path, "
                    "data_fingerprint, fingerprint_json, features_json, calibra_version, "
                    "predicted_score, heuristic_score, rubric_version, prediction_id) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    row,
                )
                ids.append(int(cursor.lastrowid))
        return ids

    def outcomes(self, *, policy: str | None = None) -> list[Outcome]:
        """All stored outcomes (oldest first), optionally of one policy; [] without a store."""
        if not self.exists:
            return []
        with self._connect(write=False) as connection:
            if not self._has_tables(connection):
                return []
            query = f"SELECT {outcome_columns(connection)} FROM outcomes"
            params: tuple[Any, ...] = ()
            if policy is not None:
                query, params = query + " WHERE policy = ?", (policy,)
            rows = connection.execute(query + " ORDER BY id", params).fetchall()
        return [_row_to_outcome(r) for r in rows]

    def save_weights(
        self,
        policy: str,
        weights: Mapping[str, float],
        *,
        n_outcomes: int,
        loo_mae_before: float | None = None,
        loo_mae_after: float | None = None,
    ) -> WeightSet:
        """Store a new version of calibrated weights for ``policy``; returns it."""
        created_at = _now()
        with self._connect(write=True) as connection:
            cursor = connection.execute(
                "INSERT INTO weights (created_at, policy, n_outcomes, weights_json, "
                "loo_mae_before, loo_mae_after) VALUES (?, ?, ?, ?, ?, ?)",
                (
                    created_at,
                    policy,
                    n_outcomes,
                    json.dumps(dict(weights), sort_keys=True),
                    loo_mae_before,
                    loo_mae_after,
                ),
            )
            version = int(cursor.lastrowid)
        return WeightSet(
            version, policy, dict(weights), n_outcomes, created_at, loo_mae_before, loo_mae_after
        )

    def weight_sets(self, *, policy: str | None = None) -> list[WeightSet]:
        """Every stored weight version (oldest first), optionally of one policy."""
        if not self.exists:
            return []
        with self._connect(write=False) as connection:
            if not self._has_tables(connection):
                return []
            rows = connection.execute(
                "SELECT version, policy, weights_json, n_outcomes, created_at, loo_mae_before, "
                "loo_mae_after FROM weights ORDER BY version"
            ).fetchall()
        sets = [WeightSet(r[0], r[1], json.loads(r[2]), r[3], r[4], r[5], r[6]) for r in rows]
        return [s for s in sets if policy is None or s.policy == policy]


def _outcome_row(outcome: Outcome) -> tuple[Any, ...]:
    success = validate_success(outcome.success)
    if outcome.policy is not None and outcome.policy not in POLICIES:
        raise OptionError(f"policy must be one of {', '.join(POLICIES)}; got '{outcome.policy}'")
    for name, mapping in (("fingerprint", outcome.fingerprint), ("features", outcome.features)):
        for key, value in mapping.items():
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise OptionError(f"{name} value '{key}' must be a finite number; got {value!r}")
    return (
        outcome.recorded_at or _now(),
        outcome.policy,
        success,
        outcome.note,
        outcome.dataset_path,
        outcome.data_fingerprint,
        json.dumps(dict(outcome.fingerprint), sort_keys=True),
        json.dumps(dict(outcome.features), sort_keys=True),
        outcome.calibra_version,
        _finite_or_none(outcome.predicted_score, "predicted_score"),
        _finite_or_none(outcome.heuristic_score, "heuristic_score"),
        outcome.rubric_version,
        outcome.prediction_id,
    )


def _finite_or_none(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise OptionError(f"'{name}' must be a finite number or null; got {value!r}")
    return float(value)
