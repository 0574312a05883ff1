"""Outcome store: WAL mode, concurrent writers, bad input, JSONL exchange, corrupt files."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
from pathlib import Path

import pytest

from calibra_engine.errors import OptionError
from calibra_engine.predict.exchange import export_jsonl, import_jsonl, salvage_jsonl
from calibra_engine.predict.store import Outcome, OutcomeStore, OutcomeStoreError, calibra_home


def _outcome(success: float, *, policy: str | None = "act", x: float = 0.0) -> Outcome:
    return Outcome(success=success, fingerprint={"a": x}, features={"a": x}, policy=policy)


def test_home_defaults_and_env(monkeypatch, tmp_path: Path):
    monkeypatch.delenv("CALIBRA_HOME", raising=False)
    assert calibra_home() == Path.home() / ".calibra"
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path))
    assert OutcomeStore().path == tmp_path / "outcomes.sqlite"


def test_record_and_read_back_in_wal_mode(tmp_path: Path):
    store = OutcomeStore(tmp_path / "home" / "outcomes.sqlite")
    assert store.outcomes() == []
    assert not store.path.exists()  # reading never creates the store
    first = store.record(_outcome(0.82, x=0.5))
    second = store.record(_outcome(0.4, policy=None))
    assert (first, second) == (1, 2)
    rows = store.outcomes()
    assert [(o.id, o.success, o.policy) for o in rows] == [(1, 0.82, "act"), (2, 0.4, None)]
    assert rows[0].fingerprint == {"a": 0.5}
    assert [o.id for o in store.outcomes(policy="act")] == [1]
    with sqlite3.connect(store.path) as connection:
        assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


@pytest.mark.parametrize("value", [-0.01, 1.01, 82.0, float("nan")])
def test_success_outside_unit_interval_is_rejected_and_nothing_is_written(tmp_path, value):
    store = OutcomeStore(tmp_path / "outcomes.sqlite")
    with pytest.raises(OptionError, match=r"in \[0, 1\]"):
        store.record(_outcome(value))
    assert not store.path.exists()


def test_unwritable_home_is_a_clear_error_and_creates_nothing(tmp_path: Path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    store = OutcomeStore(blocker / "home" / "outcomes.sqlite")
    with pytest.raises(OutcomeStoreError, match="set CALIBRA_HOME to a writable directory"):
        store.record(_outcome(0.5))
    assert blocker.read_text() == "not a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def _write_many(path: str, worker: int, n: int) -> None:
    store = OutcomeStore(path)
    for i in range(n):
        store.record(_outcome(0.5, x=worker * 1000 + i))


def test_concurrent_writers_lose_nothing(tmp_path: Path):
    path = str(tmp_path / "outcomes.sqlite")
    context = multiprocessing.get_context("fork")
    workers = [context.Process(target=_write_many, args=(path, w, 15)) for w in range(4)]
    for process in workers:
        process.start()
    for process in workers:
        process.join(timeout=60)
    assert [p.exitcode for p in workers] == [0, 0, 0, 0]
    values = sorted(o.fingerprint["a"] for o in OutcomeStore(path).outcomes())
    assert values == sorted(w * 1000 + i for w in range(4) for i in range(15))


def test_jsonl_round_trip(tmp_path: Path):
    source = OutcomeStore(tmp_path / "a.sqlite")
    source.record_many([_outcome(0.1, x=1.0), _outcome(0.9, policy="vla", x=2.0)])
    n = export_jsonl(source, tmp_path / "out.jsonl")
    assert n == 2
    target = OutcomeStore(tmp_path / "b.sqlite")
    result = import_jsonl(target, tmp_path / "out.jsonl")
    assert (result.n_imported, result.n_skipped) == (2, 0)
    assert [o.to_json_dict() for o in target.outcomes()] == [
        o.to_json_dict() for o in source.outcomes()
    ]


def test_import_skips_and_counts_bad_lines_and_keeps_good_ones(tmp_path: Path):
    good = {"success": 0.7, "fingerprint": {"a": 0.1}, "policy": "act"}
    lines = [
        json.dumps(good),
        "{not json",
        json.dumps({**good, "success": 1.7}),
        json.dumps({**good, "policy": "gpt"}),
        "",
        json.dumps({"fingerprint": {"a": 0.1}}),
        json.dumps({**good, "fingerprint": {"a": "x"}}),
        json.dumps([1, 2]),
        json.dumps({**good, "success": 0.2}),
    ]
    path = tmp_path / "in.jsonl"
    path.write_text("\n".join(lines) + "\n")
    store = OutcomeStore(tmp_path / "s.sqlite")
    result = import_jsonl(store, path)
    assert (result.n_imported, result.n_skipped) == (2, 6)
    assert [s.split(":")[0] for s in result.skipped] == [
        "line 2",
        "line 3",
        "line 4",
        "line 6",
        "line 7",
        "line 8",
    ]
    assert "missing field 'success'" in result.skipped[3]
    assert [o.success for o in store.outcomes()] == [0.7, 0.2]


def test_corrupt_store_is_a_clear_error_offering_salvage(tmp_path: Path):
    store = OutcomeStore(tmp_path / "outcomes.sqlite")
    store.path.write_bytes(b"this is not an sqlite file" * 100)
    with pytest.raises(OutcomeStoreError, match=r"outcomes export FILE\.jsonl --salvage"):
        store.outcomes()
    with pytest.raises(OutcomeStoreError, match="not a readable SQLite database"):
        store.record(_outcome(0.5))
    before = store.path.read_bytes()
    assert salvage_jsonl(store, tmp_path / "rescued.jsonl") == (0, 0)
    assert (tmp_path / "rescued.jsonl").read_text() == ""
    assert store.path.read_bytes() == before  # salvage never writes the damaged file


def test_salvage_reads_a_healthy_store(tmp_path: Path):
    store = OutcomeStore(tmp_path / "outcomes.sqlite")
    store.record_many([_outcome(0.3), _outcome(0.6)])
    assert salvage_jsonl(store, tmp_path / "r.jsonl") == (2, 0)
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    assert [json.loads(x)["success"] for x in lines] == [0.3, 0.6]


def test_salvage_recovers_the_rows_outside_a_damaged_page(tmp_path: Path):
    store = OutcomeStore(tmp_path / "outcomes.sqlite")
    store.record_many(
        [
            Outcome(success=0.5, fingerprint={"a": float(i)}, features={}, note="n" * 300)
            for i in range(200)
        ]
    )
    with sqlite3.connect(store.path) as connection:
        connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    data = bytearray(store.path.read_bytes())
    page = 4096  # SQLite's default page size
    data[5 * page : 6 * page] = b"\xab" * page  # overwrite one table page of ~10 rows
    store.path.write_bytes(bytes(data))
    with pytest.raises(OutcomeStoreError, match="malformed"):
        store.outcomes()
    n_saved, n_lost = salvage_jsonl(store, tmp_path / "rescued.jsonl")
    assert n_lost > 0
    assert n_saved + n_lost == 200
    assert n_saved >= 180
    lines = (tmp_path / "rescued.jsonl").read_text().splitlines()
    assert len(lines) == n_saved
