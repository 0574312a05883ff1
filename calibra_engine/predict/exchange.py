"""JSONL exchange of outcomes: export, import (bad lines skipped and counted), salvage."""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibra_engine.atomic import write_text_atomic
from calibra_engine.errors import CalibraError, OptionError
from calibra_engine.predict._schema import outcome_columns
from calibra_engine.predict.store import (
    POLICIES,
    Outcome,
    OutcomeStore,
    _row_to_outcome,
    validate_success,
)

__all__ = ["ImportResult", "export_jsonl", "import_jsonl", "outcome_from_json", "salvage_jsonl"]

_MAX_SALVAGE_MISSES = 1000


@dataclass(frozen=True)
class ImportResult:
    """What an import did: rows added, lines skipped with the reason for each."""

    n_imported: int
    n_skipped: int
    skipped: tuple[str, ...]


def _numbers(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, Mapping):
        raise OptionError(f"'{name}' must be an object of numbers; got {type(value).__name__}")
    out = {}
    for key, number in value.items():
        if isinstance(number, bool) or not isinstance(number, int | float):
            raise OptionError(f"'{name}.{key}' must be a number; got {number!r}")
        if not math.isfinite(number):
            raise OptionError(f"'{name}.{key}' must be finite; got {number!r}")
        out[str(key)] = float(number)
    return out


def outcome_from_json(document: Any) -> Outcome:
    """An :class:`Outcome` from one parsed JSONL line.

    Raises
    ------
    OptionError
        Not an object, ``success`` missing or outside [0, 1], unknown policy, or a
        fingerprint that is not an object of finite numbers.
    """
    if not isinstance(document, Mapping):
        raise OptionError(f"expected a JSON object; got {type(document).__name__}")
    if "success" not in document:
        raise OptionError("missing field 'success'")
    policy = document.get("policy")
    if policy is not None and policy not in POLICIES:
        raise OptionError(f"'policy' must be one of {', '.join(POLICIES)} or null; got {policy!r}")
    text = {k: document.get(k, "") for k in ("note", "dataset_path", "data_fingerprint")}
    text |= {k: document.get(k, "") for k in ("calibra_version", "recorded_at")}
    for key, value in text.items():
        if not isinstance(value, str):
            raise OptionError(f"'{key}' must be a string; got {value!r}")
    scores = {k: document.get(k) for k in ("predicted_score", "heuristic_score")}
    for key, value in scores.items():
        if value is not None and (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise OptionError(f"'{key}' must be a finite number or null; got {value!r}")
    rubric_version = document.get("rubric_version", "")
    if not isinstance(rubric_version, str):
        raise OptionError(f"'rubric_version' must be a string; got {rubric_version!r}")
    return Outcome(
        success=validate_success(document["success"]),
        fingerprint=_numbers(document.get("fingerprint"), "fingerprint"),
        features=_numbers(document.get("features", {}), "features"),
        policy=policy,
        rubric_version=rubric_version,
        **scores,
        **text,
    )


def _write_lines(outcomes: list[Outcome], path: str | Path) -> int:
    """Write JSONL via a temporary file and a rename (no half-written export)."""
    text = "".join(json.dumps(o.to_json_dict(), sort_keys=True) + "\n" for o in outcomes)
    write_text_atomic(path, text)
    return len(outcomes)


def export_jsonl(store: OutcomeStore, path: str | Path) -> int:
    """Write every stored outcome as one JSON object per line; returns the count."""
    return _write_lines(store.outcomes(), path)


def import_jsonl(store: OutcomeStore, path: str | Path) -> ImportResult:
    """Add the outcomes in a JSONL file; malformed lines are skipped and counted.

    Good lines are stored in one transaction (all good lines, or none if the store fails).

    Raises
    ------
    CalibraError
        The file cannot be read.
    OutcomeStoreError
        The store cannot be written.
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise CalibraError(f"cannot read outcomes file {path}: {err}") from err
    good, skipped = [], []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            good.append(outcome_from_json(json.loads(line)))
        except json.JSONDecodeError as err:
            skipped.append(f"line {number}: invalid JSON ({err.msg})")
        except OptionError as err:
            skipped.append(f"line {number}: {err}")
    if good:
        store.record_many(good)
    return ImportResult(len(good), len(skipped), tuple(skipped))


def _readable_rows(connection: sqlite3.Connection) -> tuple[list[Outcome], int]:
    try:
        connection.execute("SELECT count(*) FROM sqlite_master").fetchone()
    except sqlite3.DatabaseError:
        return [], 0  # not a database at all: nothing is readable
    columns = outcome_columns(connection)
    try:
        rows = connection.execute(f"SELECT {columns} FROM outcomes ORDER BY id")
        return [_row_to_outcome(r) for r in rows.fetchall()], 0
    except sqlite3.DatabaseError:
        pass
    found, n_lost, misses, row_id = [], 0, 0, 0
    while misses < _MAX_SALVAGE_MISSES:
        row_id += 1
        try:
            row = connection.execute(
                f"SELECT {columns} FROM outcomes WHERE id = ?", (row_id,)
            ).fetchone()
        except sqlite3.DatabaseError:
            n_lost, misses = n_lost + 1, misses + 1
            continue
        if row is None:
            misses += 1
            continue
        found.append(_row_to_outcome(row))
        misses = 0
    return found, n_lost


def salvage_jsonl(store: OutcomeStore, path: str | Path) -> tuple[int, int]:
    """Export the readable rows of a damaged store, read-only; returns (n_saved, n_lost).

    ``n_lost`` counts row ids that exist but could not be read (a lower bound when the
    table itself is unreadable). The damaged file is never written.
    """
    uri = f"file:{Path(store.path).resolve()}?mode=ro"
    try:
        connection = sqlite3.connect(uri, uri=True)
    except sqlite3.DatabaseError as err:
        raise CalibraError(f"cannot open {store.path} even read-only: {err}") from err
    try:
        outcomes, n_lost = _readable_rows(connection)
    finally:
        connection.close()
    return _write_lines(outcomes, path), n_lost
