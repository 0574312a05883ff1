"""How cost grows with dataset size: episode features (1k → 1M episodes), audit (1M → 10M steps).

    python -m benchmarks.bench_scale [--quick] [--max-steps 10000000] [--plot docs/img/scale.png]

Every point runs in a fresh subprocess and reports wall time and peak RSS (``ru_maxrss``; the
parent stays small, since a child's ``ru_maxrss`` starts at its parent's RSS at fork):
- features: ``coreset.features.episode_features`` on synthetic batches of 10-step episodes;
- audit, in memory: ``calibra audit PATH --json`` on a LeRobot v3.0 dataset of 50-step
  episodes (7-D action + 7-D state, 30 Hz);
- audit, streamed: the same with ``--max-memory 2GB`` (bounded chunks).
It prints a table, the log-log slope of time and memory against size (1.0 = linear), the
streamed/in-memory time ratio (target <= 1.5) and whether the streamed peak RSS stays under
the budget, and draws a log-log plot.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

BUDGET = "2GB"
BUDGET_BYTES = 2 * 10**9
STEPS_PER_EPISODE = 50
FEATURES = """
import json, resource, sys, time
import numpy as np
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.coreset.features import episode_features
n_episodes, n_steps = int(sys.argv[1]), 10
rng = np.random.default_rng(0)
action = np.cumsum(rng.normal(0, 0.01, (n_episodes * n_steps, 7)), axis=0).astype(np.float32)
batch = EpisodeBatch(action=action, state=None,
    timestamp_s=np.tile(np.arange(n_steps) / 30.0, n_episodes),
    offsets=offsets_from_lengths(np.full(n_episodes, n_steps)),
    episode_index=np.arange(n_episodes), fps_hz=30.0)
start = time.perf_counter()
episode_features(batch)
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""
WRITE = """
import sys
sys.path.insert(0, sys.argv[1])
from pathlib import Path
from benchmarks.bench_audit import make_dataset
make_dataset(Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
print("{}")
"""
AUDIT = """
import json, resource, sys, io, contextlib, time
start = time.perf_counter()
from calibra_engine.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["audit", *sys.argv[1:], "--json"])
assert code == 0
print(json.dumps({"seconds": time.perf_counter() - start,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(script: str, *args: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", script, *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    if out.returncode != 0:
        raise SystemExit(f"benchmark subprocess failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def slope(sizes: list[float], values: list[float]) -> float:
    """Least-squares slope of log(value) against log(size)."""
    return float(np.polyfit(np.log(sizes), np.log(values), 1)[0])


def bench_features(points: list[int]) -> list[dict]:
    rows = []
    for n_episodes in points:
        result = run(FEATURES, str(n_episodes))
        rows.append({"kind": "features", "size": n_episodes, **result})
        print(
            f"features  {n_episodes:>10,d} episodes  {result['seconds']:8.2f} s  "
            f"{result['max_rss_mb']:8.0f} MB",
            flush=True,
        )
    return rows


def bench_audit(points: list[int], workdir: Path) -> list[dict]:
    rows = []
    for n_steps in points:
        root = workdir / f"steps_{n_steps}"
        started = time.perf_counter()
        # in a child: a child's ru_maxrss starts at its parent's RSS at fork, so the parent
        # must never hold a big dataset itself
        run(WRITE, str(REPO), str(root), str(n_steps // STEPS_PER_EPISODE), str(STEPS_PER_EPISODE))
        written_s = time.perf_counter() - started
        for mode, extra in (("in-memory", []), ("streamed", ["--max-memory", BUDGET])):
            result = run(AUDIT, str(root), *extra)
            rows.append({"kind": f"audit {mode}", "size": n_steps, **result})
            print(
                f"audit {mode:9s} {n_steps:>10,d} steps  {result['seconds']:8.2f} s  "
                f"{result['max_rss_mb']:8.0f} MB  (dataset written in {written_s:.0f} s)",
                flush=True,
            )
        shutil.rmtree(root)
    return rows


def summarize(rows: list[dict]) -> list[str]:
    lines = ["", "| series | size | time (s) | peak RSS (MB) |", "|---|---:|---:|---:|"]
    lines += [
        f"| {r['kind']} | {r['size']:,} | {r['seconds']:.2f} | {r['max_rss_mb']:.0f} |"
        for r in rows
    ]
    lines.append("")
    for kind in dict.fromkeys(r["kind"] for r in rows):
        series = [r for r in rows if r["kind"] == kind]
        if len(series) >= 2:
            sizes = [r["size"] for r in series]
            lines.append(
                f"{kind}: time slope {slope(sizes, [r['seconds'] for r in series]):.2f}, "
                f"memory slope {slope(sizes, [r['max_rss_mb'] for r in series]):.2f} (log-log)"
            )
    memory = {r["size"]: r for r in rows if r["kind"] == "audit in-memory"}
    for r in (r for r in rows if r["kind"] == "audit streamed"):
        base = memory[r["size"]]
        under = r["max_rss_mb"] * 2**20 <= BUDGET_BYTES
        lines.append(
            f"{r['size']:,} steps: streamed/in-memory time {r['seconds'] / base['seconds']:.2f}x "
            f"(target <= 1.5x); peak RSS {r['max_rss_mb']:.0f} MB vs in-memory "
            f"{base['max_rss_mb']:.0f} MB, {'under' if under else 'OVER'} the {BUDGET} budget"
        )
    return lines


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    for kind in dict.fromkeys(r["kind"] for r in rows):
        series = [r for r in rows if r["kind"] == kind]
        sizes = [r["size"] for r in series]
        for axis, key in zip(axes, ("seconds", "max_rss_mb"), strict=True):
            values = [r[key] for r in series]
            label = f"{kind} (slope {slope(sizes, values):.2f})" if len(series) > 1 else kind
            axis.loglog(sizes, values, "o-", label=label)
    axes[0].set(xlabel="episodes (features) / steps (audit)", ylabel="wall time (s)")
    axes[1].set(xlabel="episodes (features) / steps (audit)", ylabel="peak RSS (MB)")
    axes[1].axhline(BUDGET_BYTES / 2**20, color="grey", linestyle=":", label=f"{BUDGET} budget")
    for axis in axes:
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    figure.suptitle("calibra scale: cost vs size (log-log)")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small points only")
    parser.add_argument("--max-steps", type=int, default=10_000_000)
    parser.add_argument("--plot", type=Path, default=REPO / "docs" / "img" / "scale_loglog.png")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = parser.parse_args()
    feature_points = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000, 1_000_000]
    audit_points = [100_000, 300_000] if args.quick else [1_000_000, 3_000_000, 10_000_000]
    audit_points = [n for n in audit_points if n <= args.max_steps]
    rows = bench_features(feature_points)
    with tempfile.TemporaryDirectory(prefix="calibra_scale_") as workdir:
        rows += bench_audit(audit_points, Path(workdir))
    print("\n".join(summarize(rows)))
    plot(rows, args.plot)
    print(f"plot: {args.plot}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
