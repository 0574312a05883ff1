"""First-hour fixes in ``calibra watch`` (issue #14 item 6): one summary for --once, and
duplicate messages that name the file when a copied episode keeps its episode number."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from calibra_engine.watch import Watcher, WatchOptions
from tests.formats.lerobot_fixtures import write_lerobot_v21
from tests.watch.session import FPS, FakeClock, smooth_episode

REPO = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "calibra_engine.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def test_watch_once_prints_one_final_summary(capsys) -> None:
    from calibra_engine.cli import main

    assert main(["watch", str(REPO / "assets" / "demo"), "--once"]) == 0
    out = capsys.readouterr().out
    summaries = [line for line in out.splitlines() if "episodes:" in line]
    assert summaries == [summaries[0]] and summaries[0].strip().startswith("60 episodes:")
    assert sum(line.startswith("ep ") for line in out.splitlines()) == 60


def test_copied_file_keeping_its_episode_number_is_named_by_file(tmp_path: Path) -> None:
    actions = [smooth_episode(seed) for seed in range(6)]
    root = write_lerobot_v21(tmp_path / "ds", actions, fps=FPS)
    original = root / "data" / "chunk-000" / "episode_000003.parquet"
    shutil.copy(original, root / "data" / "chunk-000" / "episode_000006.parquet")
    clock, lines = FakeClock(), []
    watcher = Watcher(root, options=WatchOptions(debounce_s=0.3), clock=clock)
    watcher.on_episode(lambda scored: lines.append(scored.line))
    watcher.step()
    clock.advance(0.31)
    watcher.step()
    copy_line = next(line for line in lines if "exact copy" in line)
    # the copy still says episode_index 3 inside: its label and its twin both name files
    assert copy_line.startswith("ep 3 (episode_000006.parquet)")
    assert "exact copy of episode 3 (data/chunk-000/episode_000003.parquet)" in copy_line
    plain = [line for line in lines if line.startswith("ep 3 ") and "exact copy" not in line]
    assert plain and plain[0].startswith("ep 3  ")  # the original keeps its short label


def test_unambiguous_twin_keeps_the_plain_number(tmp_path: Path) -> None:
    actions = [smooth_episode(seed) for seed in range(5)] + [smooth_episode(2)]
    root = write_lerobot_v21(tmp_path / "ds", actions, fps=FPS)
    clock, lines = FakeClock(), []
    watcher = Watcher(root, options=WatchOptions(debounce_s=0.3), clock=clock)
    watcher.on_episode(lambda scored: lines.append(scored.line))
    watcher.step()
    clock.advance(0.31)
    watcher.step()
    (copy_line,) = [line for line in lines if "exact copy" in line]
    assert copy_line.startswith("ep 5  ") and "exact copy of episode 2 — drop it" in copy_line
