"""SQL schema of the outcome store and its in-place migration (columns added later)."""

from __future__ import annotations

import sqlite3

__all__ = ["OUTCOME_COLUMNS", "SCHEMA", "migrate", "outcome_columns"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS outcomes (
    id INTEGER PRIMARY KEY,
    recorded_at TEXT NOT NULL,
    policy TEXT,
    success REAL NOT NULL CHECK (success >= 0 AND success <= 1),
    note TEXT NOT NULL DEFAULT '',
    dataset_path TEXT NOT NULL DEFAULT '',
    data_fingerprint TEXT NOT NULL DEFAULT '',
    fingerprint_json TEXT NOT NULL,
    features_json TEXT NOT NULL,
    calibra_version TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS predictions (
    id INTEGER PRIMARY KEY,
    recorded_at TEXT NOT NULL,
    policy TEXT,
    dataset_class TEXT NOT NULL DEFAULT 'real',
    dataset_path TEXT NOT NULL DEFAULT '',
    data_fingerprint TEXT NOT NULL DEFAULT '',
    score REAL NOT NULL,
    heuristic_score REAL NOT NULL,
    rubric_version TEXT NOT NULL DEFAULT '',
    fingerprint_json TEXT NOT NULL,
    features_json TEXT NOT NULL,
    calibra_version TEXT NOT NULL DEFAULT '',
    note TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS weights (
    version INTEGER PRIMARY KEY,
    created_at TEXT NOT NULL,
    policy TEXT NOT NULL,
    n_outcomes INTEGER NOT NULL,
    weights_json TEXT NOT NULL,
    loo_mae_before REAL,
    loo_mae_after REAL
);
"""

# columns added to ``outcomes`` after the first release: older stores get them on their next
# write (ALTER TABLE) and read them as NULL until then
_ADDED_OUTCOME_COLUMNS = {
    "predicted_score": "REAL",
    "heuristic_score": "REAL",
    "rubric_version": "TEXT NOT NULL DEFAULT ''",
    "prediction_id": "INTEGER",
}


OUTCOME_COLUMNS = (
    "id, recorded_at, policy, success, note, dataset_path, data_fingerprint, "
    "fingerprint_json, features_json, calibra_version, " + ", ".join(_ADDED_OUTCOME_COLUMNS)
)


def outcome_columns(connection: sqlite3.Connection) -> str:
    """The SELECT list for ``outcomes``: columns an older store lacks read as NULL."""
    names = [c.strip() for c in OUTCOME_COLUMNS.split(",")]
    try:
        present = {row[1] for row in connection.execute("PRAGMA table_info(outcomes)")}
    except sqlite3.DatabaseError:  # damaged schema page: read what every store version has
        present = set(names) - set(_ADDED_OUTCOME_COLUMNS)
    if not present:
        return OUTCOME_COLUMNS
    return ", ".join(name if name in present else f"NULL AS {name}" for name in names)


def migrate(connection: sqlite3.Connection) -> None:
    present = {row[1] for row in connection.execute("PRAGMA table_info(outcomes)")}
    for name, kind in _ADDED_OUTCOME_COLUMNS.items():
        if name not in present:
            connection.execute(f"ALTER TABLE outcomes ADD COLUMN {name} {kind}")
