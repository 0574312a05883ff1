"""Watch latency: episode saved -> verdict printed, p50/p95 over 100 episodes of 300 steps.

Run: ``python -m benchmarks.bench_watch [--n-episodes 100] [--interval-s 0.1]``.
A writer thread saves LeRobot v2.1 episode files into a temporary dataset while a
``Watcher`` scores them; latency is the wall time from the end of the file write to the
``on_episode`` callback. Measured twice: with the inotify observer and with polling
(``--poll-interval-s``, default 0.5 s). Targets: p95 < 1 s (inotify), < interval + 1 s (polling).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from calibra_engine.watch import Watcher, WatchOptions
from tests.formats.lerobot_fixtures import write_lerobot_v21
from tests.watch.session import FPS, faulty_episode, smooth_episode, write_v21_episode

FAULT_EVERY = 10  # every 10th episode carries an injected fault


def _episode(index: int):
    if index % FAULT_EVERY == 5:
        return faulty_episode("jerk_spikes", seed=index)
    return smooth_episode(index), None


def measure(*, n_episodes: int, interval_s: float, poll: bool, poll_interval_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = write_lerobot_v21(Path(tmp) / "ds", [smooth_episode(0)], fps=FPS)
        options = WatchOptions(debounce_s=0.3, poll=poll, poll_interval_s=poll_interval_s)
        watcher = Watcher(root, options=options)
        saved_at: dict[int, float] = {}
        scored_at: dict[int, float] = {}
        verdicts: dict[int, str] = {}
        stop = threading.Event()

        def on_episode(scored):
            scored_at[scored.episode_index] = time.time()
            verdicts[scored.episode_index] = scored.verdict

        watcher.on_episode(on_episode)
        loop = threading.Thread(target=watcher.run, kwargs={"stop": stop}, daemon=True)
        loop.start()
        time.sleep(max(1.0, poll_interval_s * 2))  # initial scan + observer start
        for index in range(1, n_episodes + 1):
            action, timestamp_s = _episode(index)
            write_v21_episode(root, index, action, timestamp_s)
            saved_at[index] = time.time()
            time.sleep(interval_s)
        deadline = time.time() + 10 + poll_interval_s
        while len(scored_at) < n_episodes + 1 and time.time() < deadline:
            time.sleep(0.05)
        stop.set()
        watcher.feed.wake.set()
        loop.join(timeout=10)
    latency_s = np.array([scored_at[i] - saved_at[i] for i in saved_at if i in scored_at])
    n_flagged = sum(verdicts.get(i) != "PASS" for i in saved_at if i % FAULT_EVERY == 5)
    return {
        "mode": watcher.mode,
        "n_scored": int(latency_s.size),
        "p50_s": float(np.percentile(latency_s, 50)),
        "p95_s": float(np.percentile(latency_s, 95)),
        "max_s": float(latency_s.max()),
        "faulty_flagged": f"{n_flagged}/{sum(1 for i in saved_at if i % FAULT_EVERY == 5)}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-episodes", type=int, default=100)
    parser.add_argument("--interval-s", type=float, default=0.1)
    parser.add_argument("--poll-interval-s", type=float, default=0.5)
    args = parser.parse_args()
    for poll in (False, True):
        result = measure(
            n_episodes=args.n_episodes,
            interval_s=args.interval_s,
            poll=poll,
            poll_interval_s=args.poll_interval_s,
        )
        print(
            f"{result['mode']:<40} scored {result['n_scored']:>3}/{args.n_episodes}  "
            f"p50 {result['p50_s']:.3f} s  p95 {result['p95_s']:.3f} s  max {result['max_s']:.3f} s"
            f"  faulty flagged {result['faulty_flagged']}"
        )


if __name__ == "__main__":
    main()
