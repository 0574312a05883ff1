"""Audit speed and memory vs a raw pyarrow read of the same LeRobot v3.0 files, in one run.

    python -m benchmarks.bench_audit [--quick]

For each synthetic dataset (7-D action + 7-D state, 30 Hz) it times, as whole processes:
- raw: ``python -c`` that imports pyarrow and reads the action/state/timestamp/episode columns
  into numpy (what any tool must at least do);
- audit: ``calibra audit PATH --json`` (load, every metric, verdicts, 1000-resample bootstrap).
It prints both wall times, their ratio, the per-step cost ratio between 50- and 200-step
episodes (an O(N^2) part would blow it up) and each process's peak RSS against the size of
the action+state arrays. Targets: audit <= 3x raw; per-step cost ratio <= 1.5;
peak RSS <= 2x arrays + 300 MB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths  # noqa: E402
from calibra_engine.formats.lerobot.write import write_lerobot_v3  # noqa: E402

N_DIMS = 7
RAW_READ = """
import json, resource, sys, glob
import numpy as np, pyarrow.parquet as pq
arrays = []
for f in sorted(glob.glob(sys.argv[1] + "/data/*/*.parquet")):
    t = pq.read_table(f, columns=["action", "observation.state", "timestamp", "episode_index"])
    for name in ("action", "observation.state"):
        col = t.column(name).combine_chunks()
        arrays.append(col.flatten().to_numpy().reshape(len(col), -1))
    arrays.append(t.column("timestamp").to_numpy())
    arrays.append(t.column("episode_index").to_numpy())
print(json.dumps({"max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""
AUDIT = """
import json, resource, sys, io, contextlib
from calibra_engine.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["audit", sys.argv[1], "--json"])
assert code == 0
print(json.dumps({"max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def make_dataset(root: Path, n_episodes: int, n_steps: int, seed: int = 0) -> Path:
    """Smooth random-walk episodes with a little noise, written as LeRobot v3.0."""
    rng = np.random.default_rng(seed)
    total = n_episodes * n_steps
    velocity = rng.normal(0, 0.01, size=(total, N_DIMS)).astype(np.float32)
    action = np.cumsum(velocity, axis=0, dtype=np.float32)
    offsets = offsets_from_lengths(np.full(n_episodes, n_steps))
    action -= np.repeat(action[offsets[:-1]], n_steps, axis=0)  # each episode starts at 0
    batch = EpisodeBatch(
        action=action,
        state=action + rng.normal(0, 1e-3, size=action.shape).astype(np.float32),
        timestamp_s=np.tile(np.arange(n_steps) / 30.0, n_episodes),
        offsets=offsets,
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )
    return write_lerobot_v3(batch, root)


def timed(script: str, path: Path) -> tuple[float, float]:
    start = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", script, str(path)],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    )
    seconds = time.perf_counter() - start
    return seconds, json.loads(out.stdout.strip().splitlines()[-1])["max_rss_mb"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10x smaller datasets")
    args = parser.parse_args()
    scale = 10 if args.quick else 1
    cases = [(5_000 // scale, 200), (20_000 // scale, 50), (100_000 // scale, 20)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n_episodes, n_steps in cases:
            path = make_dataset(Path(tmp) / f"ds_{n_episodes}x{n_steps}", n_episodes, n_steps)
            raw_s, raw_rss = timed(RAW_READ, path)
            audit_s, audit_rss = timed(AUDIT, path)
            arrays_mb = n_episodes * n_steps * N_DIMS * 4 * 2 / 2**20
            rows.append((n_episodes, n_steps, raw_s, audit_s, raw_rss, audit_rss, arrays_mb))
    print(
        f"{'episodes':>9} {'steps':>6} {'raw s':>7} {'audit s':>8} {'ratio':>6} "
        f"{'us/step':>8} {'raw RSS':>8} {'audit RSS':>10} {'RSS limit':>10}"
    )
    for n_episodes, n_steps, raw_s, audit_s, raw_rss, audit_rss, arrays_mb in rows:
        per_step_us = audit_s / (n_episodes * n_steps) * 1e6
        print(
            f"{n_episodes:>9} {n_steps:>6} {raw_s:>7.2f} {audit_s:>8.2f} {audit_s / raw_s:>6.2f} "
            f"{per_step_us:>8.3f} {raw_rss:>7.0f}M {audit_rss:>9.0f}M {2 * arrays_mb + 300:>9.0f}M"
        )
    per_step = {
        n_steps: audit_s / (n_episodes * n_steps) for n_episodes, n_steps, _, audit_s, *_ in rows
    }
    print(
        f"per-step cost, 50-step vs 200-step episodes: {per_step[50] / per_step[200]:.2f}x "
        "(target <= 1.5)"
    )


if __name__ == "__main__":
    main()
