"""Inspector responsiveness: slider change → Rerun update sent, table sort, opening a dataset.

Run: ``python -m benchmarks.bench_inspector`` (or ``python benchmarks/bench_inspector.py``);
``--browser`` adds open G1 → first traces and camera frame in headless Chromium
(:mod:`benchmarks.bench_inspector_browser`).
Targets (issues #5, #15): slider → update sent ≤ 250 ms at 50,000 episodes; episode table
sort → new page in the panel ≤ 250 ms at 50,000 episodes; opening a 100-episode dataset ≤ 3 s
to the first view. The Rerun stream goes to an in-memory sink (what is sent is the same as to
a served viewer; the network hop is not timed).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rerun as rr
import viser

from calibra_engine.audit import audit_batch
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.coreset.plan import plan_coreset
from calibra_engine.formats import load_dataset
from calibra_engine.formats.lerobot.write import write_lerobot_v3
from inspector.controller import Inspector
from inspector.ports import free_port
from inspector.recent import RecentDatasets
from inspector.session import DatasetSession
from inspector.table import EpisodeTable

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"


def synthetic_batch(n_episodes: int, n_steps: int = 30, n_dims: int = 6) -> EpisodeBatch:
    """Random-walk episodes in 20 clusters (vectorized; no per-episode loop)."""
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 1, (20, n_dims))[rng.integers(0, 20, n_episodes)]
    steps = rng.normal(0, 0.02, (n_episodes, n_steps, n_dims)).cumsum(axis=1)
    action = (steps + centres[:, None, :]).reshape(-1, n_dims).astype(np.float32)
    return EpisodeBatch(
        action=action,
        state=action.copy(),
        timestamp_s=np.tile(np.arange(n_steps) / 30.0, n_episodes),
        offsets=offsets_from_lengths(np.full(n_episodes, n_steps)),
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )


def make_inspector(tmp: Path) -> tuple[Inspector, viser.ViserServer, list]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    memories: list = []

    def recording() -> rr.RecordingStream:
        rec = rr.RecordingStream("calibra_bench", recording_id=f"bench-{len(memories)}")
        memories.append(rec.memory_recording())
        return rec

    inspector = Inspector(
        server, make_recording=recording, planner=plan_coreset,
        recent=RecentDatasets(tmp / "recent.json"), export_dir=str(tmp),
    )  # fmt: skip
    return inspector, server, memories


def bench_slider(n_episodes: int, tmp: Path, *, n_moves: int = 30) -> None:
    started = time.perf_counter()
    batch = synthetic_batch(n_episodes)
    report = audit_batch(batch, dataset_metrics=False)
    session = DatasetSession("synthetic", batch, report, plan_coreset, n_keep=n_episodes // 3)
    session.use_strategy("calibra")
    prepared = time.perf_counter() - started
    inspector, server, memories = make_inspector(tmp)
    try:
        with inspector._lock:
            inspector._show_session(session)
        inspector.rec.flush()
        memories[-1].drain_as_bytes()
        times = []
        for percent in np.linspace(5, 95, n_moves).round().astype(int):
            t0 = time.perf_counter()
            inspector.panel.gui_retention.value = int(percent)
            inspector.rec.flush()  # the class-id update has left the batcher
            times.append(time.perf_counter() - t0)
        sent = len(memories[-1].drain_as_bytes())
    finally:
        inspector.close()
        server.stop()
    print(
        f"slider @ {n_episodes:>6} episodes: median {1e3 * statistics.median(times):.1f} ms, "
        f"max {1e3 * max(times):.1f} ms over {n_moves} moves "
        f"({sent / n_moves / 1e3:.0f} kB sent per move; setup {prepared:.1f} s)  target ≤ 250 ms"
    )
    bench_table_sort(session, tmp)


def bench_table_sort(session: DatasetSession, tmp: Path) -> None:
    """Sort the episode table by every column (first sort of a column includes its argsort)."""
    inspector, server, _ = make_inspector(tmp)
    try:
        t0 = time.perf_counter()
        table = EpisodeTable(session.report)
        built = time.perf_counter() - t0
        with inspector._lock:
            inspector._show_session(session)
        panel = inspector.table_panel
        first, again = [], []
        for descending in (False, True):
            panel.gui_descending.value = descending
            for column in inspector.table.columns:
                t0 = time.perf_counter()
                panel.gui_sort.value = column  # callback: sort, page HTML, row options sent
                (first if not descending else again).append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        panel.gui_filter.value = "flagged"
        filtered = time.perf_counter() - t0
    finally:
        inspector.close()
        server.stop()
    n = session.n_episodes
    print(
        f"table sort @ {n:>6} episodes: median {1e3 * statistics.median(first):.1f} ms, max "
        f"{1e3 * max(first):.1f} ms over {len(first)} columns (ascending, argsort included); "
        f"descending median {1e3 * statistics.median(again):.1f} ms; filter 'flagged' "
        f"{1e3 * filtered:.1f} ms  target ≤ 250 ms; table built in {1e3 * built:.0f} ms "
        f"({table.n_pages} pages) when the dataset opens"
    )


def write_hundred(tmp: Path) -> Path:
    demo = load_dataset(DEMO)
    positions = np.arange(100) % demo.n_episodes
    subset = demo.select(positions)
    from dataclasses import replace

    subset = replace(subset, episode_index=np.arange(100), task_index=None)
    out = tmp / "demo100"
    write_lerobot_v3(subset, out, tasks=["demo"], robot_type="calibra_demo_arm")
    return out


def bench_open(tmp: Path) -> None:
    path = write_hundred(tmp)
    inspector, server, _ = make_inspector(tmp)
    try:
        results = []
        for _ in range(3):
            t0 = time.perf_counter()
            inspector.open(str(path)).result(timeout=60)
            results.append(time.perf_counter() - t0)
    finally:
        inspector.close()
        server.stop()
    print(
        f"open 100 episodes → first view: first {results[0]:.2f} s, then "
        f"{min(results[1:]):.2f} s (load + audit + plan + all views logged)  target ≤ 3 s"
    )


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bench_open(tmp)
        for n in (1_000, 50_000):
            bench_slider(n, tmp)
    if "--browser" in sys.argv:  # headless Chromium: slow, and it loads the shared CPU
        from benchmarks.bench_inspector_browser import bench_open_g1_browser

        bench_open_g1_browser()


if __name__ == "__main__":
    main()
