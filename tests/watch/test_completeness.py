import os
import stat

import numpy as np
import pyarrow.parquet as pq
import pytest

from calibra_engine.watch.completeness import FileGate, check_readable, file_signature
from tests.formats.lerobot_fixtures import episode_table
from tests.watch.session import FakeClock, smooth_episode


def _parquet_bytes(tmp_path) -> bytes:
    path = tmp_path / "whole.parquet"
    pq.write_table(episode_table(smooth_episode(0), None, episode_index=0), path)
    return path.read_bytes()


def test_debounce_waits_for_a_stable_signature(tmp_path):
    data = _parquet_bytes(tmp_path)
    clock, messages = FakeClock(), []
    gate = FileGate(tmp_path, debounce_s=0.3, clock=clock, report=messages.append)
    target = tmp_path / "episode_000000.parquet"
    target.write_bytes(data)
    assert not gate.ready(target, "parquet")  # first sight: not stable yet
    clock.advance(0.29)
    assert not gate.ready(target, "parquet")
    clock.advance(0.02)  # 0.31 s unchanged >= 0.3 s
    assert gate.ready(target, "parquet")
    assert messages == []


def test_slow_chunked_writer_is_never_read_half_way(tmp_path):
    """Write a parquet file in 10 chunks with long pauses: it is admitted only when whole."""
    data = _parquet_bytes(tmp_path)
    clock, messages = FakeClock(), []
    gate = FileGate(
        tmp_path, debounce_s=0.3, corrupt_after_s=5.0, clock=clock, report=messages.append
    )
    target = tmp_path / "episode_000001.parquet"
    chunk = len(data) // 10 + 1
    with open(target, "wb") as handle:
        for start in range(0, len(data), chunk):
            handle.write(data[start : start + chunk])
            handle.flush()
            os.utime(target, ns=(0, 10**9 * (start + 1)))  # mtime changes with every chunk
            if start + chunk < len(data):
                clock.advance(1.0)  # a pause longer than the debounce window
                assert not gate.ready(target, "parquet")  # stable but no footer yet
                assert not gate.ready(target, "parquet")
    clock.advance(1.0)
    assert not gate.ready(target, "parquet")  # the final signature is seen for the first time
    clock.advance(0.3)
    assert gate.ready(target, "parquet")
    assert messages == []  # incomplete for < corrupt_after_s each time: never called corrupt


def test_closed_file_skips_the_debounce(tmp_path):
    data = _parquet_bytes(tmp_path)
    gate = FileGate(tmp_path, debounce_s=10.0, clock=FakeClock())
    target = tmp_path / "a.parquet"
    target.write_bytes(data)
    gate.mark_closed(target)
    assert gate.ready(target, "parquet")


def test_corrupt_file_reported_once_then_retried_when_it_changes(tmp_path):
    clock, messages = FakeClock(), []
    gate = FileGate(
        tmp_path, debounce_s=0.1, corrupt_after_s=1.0, clock=clock, report=messages.append
    )
    target = tmp_path / "sub" / "bad.parquet"
    target.parent.mkdir()
    target.write_bytes(b"PAR1 this is not parquet")
    for _ in range(5):
        clock.advance(0.5)
        assert not gate.ready(target, "parquet")
    assert len(messages) == 1
    assert messages[0].startswith("skipped sub/bad.parquet: expected a complete file")
    assert gate.is_failed(target)
    target.write_bytes(_parquet_bytes(tmp_path))  # repaired: new signature, tried again
    clock.advance(0.2)
    assert not gate.ready(target, "parquet")
    clock.advance(0.2)
    assert gate.ready(target, "parquet")
    assert len(messages) == 1


def test_patient_file_is_waited_for_never_called_corrupt(tmp_path):
    clock, messages = FakeClock(), []
    gate = FileGate(
        tmp_path, debounce_s=0.1, corrupt_after_s=0.5, clock=clock, report=messages.append
    )
    target = tmp_path / "file-000.parquet"
    target.write_bytes(b"PAR1 rows without a footer yet")
    for _ in range(10):
        clock.advance(1.0)
        assert not gate.ready(target, "parquet", patient=True)
    assert messages == ["waiting for the recorder to finalize file-000.parquet (not readable yet)"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files regardless of permissions")
def test_permission_denied_is_reported_not_raised(tmp_path):
    target = tmp_path / "locked.parquet"
    target.write_bytes(_parquet_bytes(tmp_path))
    target.chmod(0)
    try:
        messages = []
        clock = FakeClock()
        gate = FileGate(tmp_path, debounce_s=0.0, clock=clock, report=messages.append)
        assert not gate.ready(target, "parquet")
        assert messages == ["cannot read locked.parquet: permission denied; skipped"]
    finally:
        target.chmod(stat.S_IRUSR | stat.S_IWUSR)


def test_check_readable_reasons(tmp_path):
    assert check_readable(tmp_path / "gone.parquet", "parquet") == "vanished"
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n half written")
    assert "no MCAP footer magic" in check_readable(tmp_path / "x.mcap", "mcap")
    assert file_signature(tmp_path / "gone.parquet") is None
    good = tmp_path / "ok.parquet"
    good.write_bytes(_parquet_bytes(tmp_path))
    assert check_readable(good, "parquet") is None
    assert file_signature(good).size == good.stat().st_size


def test_vanished_file_is_forgotten_quietly(tmp_path):
    messages = []
    clock = FakeClock()
    gate = FileGate(tmp_path, debounce_s=0.1, clock=clock, report=messages.append)
    target = tmp_path / "tmp.parquet"
    target.write_bytes(b"partial")
    assert not gate.ready(target, "parquet")
    target.unlink()
    clock.advance(1.0)
    assert not gate.ready(target, "parquet")
    assert gate.n_pending == 0
    assert messages == []
    assert np.isfinite(clock())


def test_permission_denied_simulated(tmp_path, monkeypatch):
    from calibra_engine.watch import completeness

    def denied(path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setitem(completeness._CHECKS, "parquet", denied)
    target = tmp_path / "locked.parquet"
    target.write_bytes(b"x")
    messages = []
    gate = FileGate(tmp_path, debounce_s=0.0, clock=FakeClock(), report=messages.append)
    assert not gate.ready(target, "parquet")
    assert not gate.ready(target, "parquet")  # reported once
    assert messages == ["cannot read locked.parquet: permission denied; skipped"]
