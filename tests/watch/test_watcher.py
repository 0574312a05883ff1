import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from calibra_engine.errors import DatasetError, OptionError
from calibra_engine.watch import Watcher, WatchOptions
from tests.formats.lerobot_fixtures import episode_table, write_lerobot_v3, write_lerobot_v21
from tests.watch.session import FPS, FakeClock, faulty_episode, smooth_episode, write_v21_episode

REPO = Path(__file__).resolve().parents[2]
FAULTS = {4: "jerk_spikes", 7: "dropped_frames", 9: "frozen_block", 11: "exact_duplicate"}


def _session_episode(index):
    if index not in FAULTS:
        return smooth_episode(index), None
    twin = smooth_episode(2) if FAULTS[index] == "exact_duplicate" else None
    return faulty_episode(FAULTS[index], seed=index, twin=twin)


def _watcher(root, clock, **kwargs):
    options = WatchOptions(debounce_s=0.3, corrupt_after_s=1.0)
    return Watcher(root, options=options, clock=clock, **kwargs)


def test_simulated_recording_session_v21(tmp_path):
    """Episodes appear one by one (with injected faults); each gets one correct verdict."""
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(0)], fps=FPS)
    clock, lines, messages = FakeClock(), [], []
    watcher = _watcher(root, clock)
    watcher.on_episode(lambda scored: lines.append(scored.line))
    watcher.on_message(messages.append)
    assert watcher.step() == []  # seen, not yet stable
    clock.advance(0.31)
    assert [s.episode_index for s in watcher.step()] == [0]
    verdicts = {0: "PASS"}
    for index in range(1, 13):
        action, timestamp_s = _session_episode(index)
        write_v21_episode(root, index, action, timestamp_s)
        assert watcher.step() == []
        clock.advance(0.31)
        (scored,) = watcher.step()
        assert scored.episode_index == index
        verdicts[index] = scored.verdict
    expected = {i: "PASS" for i in range(13)} | {4: "WARN", 7: "WARN", 9: "FAIL", 11: "FAIL"}
    assert verdicts == expected
    by_index = {int(line.split()[1]): line for line in lines}
    assert "steps dropped at " in by_index[7] and "check the camera/USB bandwidth" in by_index[7]
    assert "RE-RECORD: the action stream froze for" in by_index[9]
    assert "exact copy of episode 2" in by_index[11]
    assert "move more smoothly" in by_index[4]
    assert watcher.summary().verdict_counts == {"PASS": 9, "WARN": 2, "FAIL": 2}
    assert messages == []


def test_v3_episodes_scored_as_announced_once_rows_are_readable(tmp_path):
    actions = [smooth_episode(i) for i in range(4)]
    root = write_lerobot_v3(tmp_path / "ds", actions[:2], fps=FPS)
    clock, messages = FakeClock(), []
    watcher = _watcher(root, clock)
    watcher.on_message(messages.append)
    watcher.step()
    clock.advance(0.31)
    assert [s.episode_index for s in watcher.step()] == [0, 1]
    # the recorder announces episodes 2 and 3 but holds the data file open (no footer yet)
    data = root / "data" / "chunk-000" / "file-001.parquet"
    tables = [
        episode_table(a, None, episode_index=i, start_index=300 * i)
        for i, a in enumerate(actions)
        if i >= 2
    ]
    data.write_bytes(b"PAR1" + b"\0" * 4096)
    index = root / "meta" / "episodes" / "chunk-000" / "file-001.parquet"
    pq.write_table(
        pa.table(
            {
                "episode_index": pa.array([2, 3]),
                "length": pa.array([300, 300]),
                "data/chunk_index": pa.array([0, 0]),
                "data/file_index": pa.array([1, 1]),
            }
        ),
        index,
    )
    for _ in range(5):
        clock.advance(0.5)
        assert watcher.step() == []
    assert messages == [
        "waiting for the recorder to finalize data/chunk-000/file-001.parquet (not readable yet)"
    ]
    pq.write_table(pa.concat_tables(tables), data)  # finalized
    watcher.step()
    clock.advance(0.31)
    assert [s.episode_index for s in watcher.step()] == [2, 3]
    assert watcher.step() == []


def test_hdf5_new_demos_in_a_file_and_mcap_files(tmp_path):
    import h5py

    from tests.formats.mcap_fixtures import joint_trajectory, write_json_mcap

    hdf5_dir = tmp_path / "hdf5"
    hdf5_dir.mkdir()
    path = hdf5_dir / "demos.hdf5"
    with h5py.File(path, "w") as h5:
        h5.create_group("data").create_dataset("demo_0/actions", data=smooth_episode(0))
    clock = FakeClock()
    watcher = _watcher(hdf5_dir, clock)
    watcher.step()
    clock.advance(0.31)
    assert [(s.episode_index, s.source) for s in watcher.step()] == [(0, "demos.hdf5")]
    with h5py.File(path, "a") as h5:
        h5["data"].create_dataset("demo_1/actions", data=smooth_episode(1))
    watcher.step()
    clock.advance(0.31)
    (scored,) = watcher.step()
    assert scored.episode_index == 1
    assert scored.line.startswith("ep 1 (demos.hdf5)")

    mcap_dir = tmp_path / "mcap"
    mcap_dir.mkdir()
    watcher = _watcher(mcap_dir, clock)
    for number in (3, 4):
        positions, stamps = joint_trajectory(200, seed=number)
        write_json_mcap(mcap_dir / f"episode_{number:03d}.mcap", positions, stamps)
    watcher.step()
    clock.advance(0.31)
    assert [s.episode_index for s in watcher.step()] == [3, 4]


def test_corrupt_and_deleted_files_do_not_stop_the_watcher(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(i) for i in range(3)], fps=FPS)
    bad = root / "data" / "chunk-000" / "episode_000003.parquet"
    bad.write_bytes(b"PAR1 garbage garbage")
    gone = write_v21_episode(root, 4, smooth_episode(4))
    clock, messages = FakeClock(), []
    watcher = _watcher(root, clock)
    watcher.on_message(messages.append)
    watcher.step()
    gone.unlink()  # deleted before it was read
    write_v21_episode(root, 5, smooth_episode(5))
    scored = []
    for _ in range(6):
        clock.advance(0.31)
        scored += watcher.step()
    assert [s.episode_index for s in scored] == [0, 1, 2, 5]
    assert len(messages) == 1
    assert messages[0].startswith("skipped data/chunk-000/episode_000003.parquet: expected a")


def test_bad_directory_and_format_are_clear_errors(tmp_path):
    with pytest.raises(
        DatasetError, match=r"expected a directory to watch at .*missing; found nothing"
    ):
        Watcher(tmp_path / "missing")
    with pytest.raises(
        OptionError, match="watch format must be one of auto, lerobot, hdf5, mcap; found 'rlds'"
    ):
        Watcher(tmp_path, format="rlds")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "calibra_engine.cli",
            "watch",
            str(tmp_path / "missing"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=30,
    )
    assert result.returncode == 2
    assert "calibra: error: expected a directory to watch" in result.stderr


def test_inotify_end_to_end_latency(tmp_path):
    """Real observer: an episode written while watching is reported promptly.

    The bound is 2 s, not the 1 s target, so a loaded CI machine does not flake; the target
    itself is measured by benchmarks/bench_watch.py (p95 0.49 s on the dev machine).
    """
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(0)], fps=FPS)
    watcher = Watcher(root, options=WatchOptions(debounce_s=0.2))
    stop, seen = threading.Event(), []

    def collect():
        for scored in watcher.episodes(stop=stop):
            seen.append((scored.episode_index, time.time()))

    thread = threading.Thread(target=collect, daemon=True)
    thread.start()
    deadline = time.time() + 10
    while not seen and time.time() < deadline:
        time.sleep(0.02)
    written_at = time.time()
    write_v21_episode(root, 1, smooth_episode(1))
    while len(seen) < 2 and time.time() < deadline + 5:
        time.sleep(0.02)
    stop.set()
    thread.join(timeout=5)
    assert [index for index, _ in seen] == [0, 1]
    assert seen[1][1] - written_at < 2.0


def _run_watcher(root, log):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "calibra_engine.cli",
            "watch",
            str(root),
            "--log",
            str(log),
            "--debounce-s",
            "0.1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=REPO,
    )


def _wait_for_lines(log, n, timeout_s=15.0):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if log.exists() and len(log.read_text().splitlines()) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(
        f"log has {len(log.read_text().splitlines()) if log.exists() else 0} lines; expected {n}"
    )


# slow: a real watcher process is killed mid-session and restarted (process start-up, debounce)
@pytest.mark.slow
def test_kill_mid_session_and_restart_logs_every_episode_once(tmp_path):
    root = write_lerobot_v21(tmp_path / "ds", [smooth_episode(i) for i in range(3)], fps=FPS)
    log = tmp_path / "watch.jsonl"
    process = _run_watcher(root, log)
    try:
        _wait_for_lines(log, 3)
        for index in (3, 4):
            write_v21_episode(root, index, smooth_episode(index))
        _wait_for_lines(log, 5)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    with open(log, "a") as handle:  # as if killed in the middle of writing a record
        handle.write('{"source": "data/chunk-000/episode_000005.parq')
    for index in (5, 6):  # saved while the watcher was down
        write_v21_episode(root, index, smooth_episode(index))
    process = _run_watcher(root, log)
    try:
        _wait_for_lines(log, 7)
        write_v21_episode(root, 7, smooth_episode(7))
        _wait_for_lines(log, 8)
        time.sleep(0.3)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert sorted(r["episode_index"] for r in records) == list(range(8))
    assert all(r["verdict"] == "PASS" for r in records)
    assert os.path.getsize(log) == len(log.read_bytes())
