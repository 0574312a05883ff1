"""Audit speed and memory vs a raw pyarrow read of the same LeRobot v3.0 files, in one run.

    python -m benchmarks.bench_audit [--quick] [--no-reference] [--repeat N]

Every number is a whole process (start-up, imports, load, audit, JSON out): wall time,
CPU time (user + system, steadier on a busy machine) and peak RSS (``os.wait4``), on
synthetic LeRobot v3.0 datasets written first (smooth random walks, action and state of
the same width, 30 Hz, 5% of the episodes with one injected fault, the kinds in turn
except NaN, on which the reference aborts):
- raw: a ``python -c`` that imports pyarrow and reads the action/state/timestamp/episode
  columns into numpy (what any tool must at least do), measured beside each audit;
- audit: ``python -m calibra_engine.cli audit PATH --json`` from this checkout;
- reference: ``calibra audit PATH --json`` of calibra-robotics 0.13.1 (the reference
  implementation) on the 1M-step files, installed with pip into a separate venv under
  ``~/.cache/calibra-bench`` (``$CALIBRA_BENCH_CACHE``); never a project dependency. It
  exits 1 when it finds issues, which counts as a successful run.
Then a sweep over the action width D (4 episodes x 60 steps) prints time and peak RSS
against D with their log-log slopes, and ``--help`` is timed. The last block prints every
target of issue #13 with its measured value and PASS/MISS. Machines are shared: ratios
from the same run are what counts, and the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths  # noqa: E402
from calibra_engine.faultinject import FAULT_KINDS, inject  # noqa: E402
from calibra_engine.formats.lerobot.write import write_lerobot_v3  # noqa: E402

N_DIMS = 7
# calibra-robotics 0.13.1 aborts on NaN actions ("autodetected range of [nan, nan] is not
# finite", exit 1), so the benchmark files carry every other fault kind
BENCH_FAULT_KINDS = tuple(k for k in FAULT_KINDS if k != "nan_values")
REFERENCE = "calibra-robotics[lerobot]==0.13.1"  # the extra brings pyarrow for LeRobot
RAW_READ = """
import glob, sys
import pyarrow.parquet as pq
arrays = []
for f in sorted(glob.glob(sys.argv[1] + "/data/*/*.parquet")):
    t = pq.read_table(f, columns=["action", "observation.state", "timestamp", "episode_index"])
    for name in ("action", "observation.state"):
        col = t.column(name).combine_chunks()
        arrays.append(col.flatten().to_numpy().reshape(len(col), -1))
    arrays.append(t.column("timestamp").to_numpy())
    arrays.append(t.column("episode_index").to_numpy())
"""


def make_dataset(
    root: Path,
    n_episodes: int,
    n_steps: int,
    seed: int = 0,
    *,
    n_dims: int = N_DIMS,
    fault_rate: float = 0.0,
) -> Path:
    """Smooth random-walk episodes (each starts at 0), written as LeRobot v3.0.

    ``fault_rate`` of the episodes (never the first) get one injected fault, the kinds of
    :data:`BENCH_FAULT_KINDS` in turn (a kind that needs longer episodes is skipped).
    """
    rng = np.random.default_rng(seed)
    total = n_episodes * n_steps
    action = np.cumsum(rng.normal(0, 0.01, size=(total, n_dims)), axis=0, dtype=np.float32)
    offsets = offsets_from_lengths(np.full(n_episodes, n_steps))
    action -= np.repeat(action[offsets[:-1]], n_steps, axis=0)
    timestamp_s = np.tile(np.arange(n_steps) / 30.0, n_episodes)
    n_faulty = round(fault_rate * n_episodes)
    if n_faulty:
        action, timestamp_s, offsets = _inject_faults(action, timestamp_s, offsets, n_faulty, rng)
    batch = EpisodeBatch(
        action=action,
        state=action + rng.normal(0, 1e-3, size=action.shape).astype(np.float32),
        timestamp_s=timestamp_s,
        offsets=offsets,
        episode_index=np.arange(offsets.size - 1),
        fps_hz=30.0,
    )
    return write_lerobot_v3(batch, root)


def _inject_faults(action, timestamp_s, offsets, n_faulty, rng):
    actions = np.split(action, offsets[1:-1])
    times = np.split(timestamp_s, offsets[1:-1])
    scale = np.ptp(action[:100_000], axis=0).astype(np.float64) / 4
    chosen = rng.choice(np.arange(1, len(actions)), size=n_faulty, replace=False)
    for k, episode in enumerate(chosen):  # benchmark set-up: a loop over faulty episodes
        kind = BENCH_FAULT_KINDS[k % len(BENCH_FAULT_KINDS)]
        twin = actions[episode - 1] if kind.endswith("duplicate") else None
        try:
            hit = inject(
                kind, actions[episode], times[episode], scale=scale, rng=int(episode), twin=twin
            )
        except ValueError:  # e.g. dropped frames need longer episodes
            continue
        actions[episode], times[episode] = hit.action, hit.timestamp_s
    lengths = np.array([len(a) for a in actions])
    return np.concatenate(actions), np.concatenate(times), offsets_from_lengths(lengths)


MEASURE = """
import os, subprocess, sys, time
sink = open(sys.argv[1], "wb") if sys.argv[1] != "-" else subprocess.DEVNULL
start = time.perf_counter()
child = subprocess.Popen(sys.argv[2:], stdout=sink)
_, status, usage = os.wait4(child.pid, 0)
cpu = usage.ru_utime + usage.ru_stime
print(time.perf_counter() - start, usage.ru_maxrss, os.waitstatus_to_exitcode(status), cpu)
"""


def measure(
    command: list[str], *, ok_codes: tuple[int, ...] = (0,), stdout: Path | None = None
) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of one whole process running ``command``.

    A small launcher process starts it and reads its rusage with ``os.wait4``: a child's
    ``ru_maxrss`` starts at its parent's RSS at fork, and this benchmark's own process
    holds datasets, so it must not be the parent. ``stdout`` keeps the output (else
    discarded).
    """
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", MEASURE, str(stdout or "-"), *command],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    seconds, max_rss_kb, code, cpu_s = out.stdout.split()
    if int(code) not in ok_codes or (stdout is not None and not stdout.stat().st_size):
        raise RuntimeError(f"{' '.join(command[:4])} exited {code}: {out.stderr[-800:]}")
    return float(seconds), int(max_rss_kb) / 1024, float(cpu_s)


def best(command: list[str], repeat: int, **kwargs) -> tuple[float, float, float]:
    """Fastest wall time, largest peak RSS and least CPU time of ``repeat`` runs."""
    return _best([measure(command, **kwargs) for _ in range(repeat)])


def _best(runs: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    return min(r[0] for r in runs), max(r[1] for r in runs), min(r[2] for r in runs)


def best_pair(
    baseline: list[str], command: list[str], repeat: int
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """:func:`best` of two commands run alternately (baseline, command, baseline, ...).

    On these shared virtual machines the CPU time lost to neighbours drifts over tens of
    seconds; alternating puts both commands under the same drift, so their ratio moves less
    than that of two blocks run one after the other.
    """
    runs = [(measure(baseline), measure(command)) for _ in range(repeat)]
    return _best([r[0] for r in runs]), _best([r[1] for r in runs])


def audit_command(path: Path) -> list[str]:
    return [sys.executable, "-m", "calibra_engine.cli", "audit", str(path), "--json"]


def raw_command(path: Path) -> list[str]:
    return [sys.executable, "-c", RAW_READ, str(path)]


def reference_calibra() -> Path:
    """The ``calibra`` script of calibra-robotics 0.13.1 in its own cached venv."""
    cache = Path(os.environ.get("CALIBRA_BENCH_CACHE", Path.home() / ".cache" / "calibra-bench"))
    venv = cache / "ref-0.13.1"
    installed = venv / "calibra-bench-installed"  # written once pip has succeeded
    if not installed.exists():
        print(f"installing {REFERENCE} into {venv} (once) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", REFERENCE]
        subprocess.run(pip, check=True)
        installed.write_text(REFERENCE + "\n")
    return venv / "bin" / "calibra"


def slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log(y) against log(x)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _size_cases(root: Path, quick: bool, repeat: int) -> list[dict]:
    scale = 10 if quick else 1
    specs = [
        ("1M steps", 5_000 // scale, 200, N_DIMS),
        ("100,000 x 20", 100_000 // scale, 20, N_DIMS),
        ("200 x 1,000 x 100-D", 200 // scale, 1_000, 100),
    ]
    rows = []
    for name, n_episodes, n_steps, n_dims in specs:
        path = make_dataset(
            root / f"ds_{n_episodes}x{n_steps}x{n_dims}",
            n_episodes,
            n_steps,
            n_dims=n_dims,
            fault_rate=0.05,
        )
        (raw_s, raw_mb, raw_cpu), (audit_s, audit_mb, audit_cpu) = best_pair(
            raw_command(path), audit_command(path), repeat
        )
        rows.append(
            dict(
                name=name,
                path=path,
                episodes=n_episodes,
                steps=n_steps,
                dims=n_dims,
                raw_s=raw_s,
                raw_cpu=raw_cpu,
                audit_cpu=audit_cpu,
                raw_mb=raw_mb,
                audit_s=audit_s,
                audit_mb=audit_mb,
            )
        )
        print(
            f"{name:>22} {n_episodes:>8} x {n_steps:<5} {n_dims:>4}-D  raw {raw_s:6.2f} s "
            f"{raw_mb:6.0f} MB  audit {audit_s:6.2f} s {audit_mb:6.0f} MB  "
            f"ratio {audit_s / raw_s:5.2f}x (CPU {audit_cpu / raw_cpu:5.2f}x)",
            flush=True,
        )
    return rows


def _width_sweep(root: Path, dims: tuple[int, ...], repeat: int) -> list[tuple[int, float, float]]:
    out = []
    for n_dims in dims:
        path = make_dataset(root / f"wide_{n_dims}", 4, 60, n_dims=n_dims)
        seconds, peak_mb, _ = best(audit_command(path), repeat)
        out.append((n_dims, seconds, peak_mb))
        print(
            f"{'wide 4 x 60':>22} {n_dims:>7}-D  audit {seconds:6.2f} s {peak_mb:7.0f} MB",
            flush=True,
        )
    return out


def _help_seconds(repeat: int) -> float:
    command = [sys.executable, "-m", "calibra_engine.cli", "--help"]
    return float(np.median([measure(command)[0] for _ in range(max(5, repeat))]))


def _targets(sizes, sweep, reference_s, help_s) -> list[tuple[str, str, bool]]:
    by_name = {row["name"]: row for row in sizes}
    big, many, wide = by_name["1M steps"], by_name["100,000 x 20"], by_name["200 x 1,000 x 100-D"]
    ratio = lambda row: row["audit_s"] / row["raw_s"]  # noqa: E731
    out = [
        ("1M steps: audit <= 3x raw read", f"{ratio(big):.2f}x", ratio(big) <= 3),
        ("100,000 x 20: audit <= 5x raw read", f"{ratio(many):.2f}x", ratio(many) <= 5),
        ("200 x 1,000 x 100-D: audit <= 4x raw read", f"{ratio(wide):.2f}x", ratio(wide) <= 4),
        (
            "1M steps: peak RSS <= raw RSS + 300 MB",
            f"{big['audit_mb']:.0f} MB vs {big['raw_mb'] + 300:.0f} MB",
            big["audit_mb"] <= big["raw_mb"] + 300,
        ),
    ]
    if reference_s is not None:
        speedup = reference_s / big["audit_s"]
        out.append(
            (
                "1M steps: >= 20x faster than calibra-robotics 0.13.1",
                f"{speedup:.1f}x",
                speedup >= 20,
            )
        )
    for n_dims, seconds, peak_mb in sweep:
        if n_dims >= 1000:
            out.append(
                (
                    f"wide 4 x 60 x {n_dims}-D: <= 5 s and <= 1 GB",
                    f"{seconds:.2f} s, {peak_mb:.0f} MB",
                    seconds <= 5 and peak_mb <= 1024,
                )
            )
    dims = [d for d, *_ in sweep]
    time_slope = slope(dims, [s for _, s, _ in sweep])
    rss_slope = slope(dims, [m for *_, m in sweep])
    out.append(("D sweep: log-log slope of time <= 1.1", f"{time_slope:.2f}", time_slope <= 1.1))
    out.append(("D sweep: log-log slope of peak RSS <= 1.1", f"{rss_slope:.2f}", rss_slope <= 1.1))
    out.append(("calibra --help <= 0.3 s", f"{help_s:.3f} s", help_s <= 0.3))
    return out


def _reference(big: dict) -> float:
    """Time calibra-robotics 0.13.1 on the 1M-step files; check it read every episode."""
    report = big["path"].parent / "reference.json"
    command = [str(reference_calibra()), "audit", str(big["path"]), "--json"]
    seconds, peak_mb, cpu_s = measure(command, ok_codes=(0, 1), stdout=report)
    try:  # exit 1 means "issues found" or an error: only a report tells them apart
        n_read = json.loads(report.read_text()).get("n_episodes")
    except json.JSONDecodeError:
        raise RuntimeError("calibra-robotics exited without a JSON report") from None
    if n_read != big["episodes"]:
        raise RuntimeError(f"calibra-robotics read {n_read} episodes of {big['episodes']}")
    print(
        f"{'calibra-robotics 0.13.1':>22} on the 1M-step files: {seconds:6.2f} s "
        f"{peak_mb:6.0f} MB ({seconds / big['audit_s']:.1f}x our audit time, "
        f"CPU {cpu_s / big['audit_cpu']:.1f}x)",
        flush=True,
    )
    return seconds


def _compile_package() -> None:
    """Byte-compile calibra_engine once, as ``pip install`` does for a wheel.

    An editable checkout run with ``PYTHONDONTWRITEBYTECODE=1`` (as these machines set it)
    would otherwise compile ~50 modules from source in every timed process (~0.08 s), a
    cost no installed copy pays; calibra-robotics, pip-installed, is compiled already.
    """
    import compileall

    compileall.compile_dir(REPO / "calibra_engine", quiet=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10x smaller size cases")
    parser.add_argument("--no-reference", action="store_true", help="skip calibra-robotics 0.13.1")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="runs per process (best time; raw read and audit alternate)",
    )
    args = parser.parse_args()
    print(f"start: {_load()}; {os.cpu_count()} CPUs", flush=True)
    _compile_package()
    with tempfile.TemporaryDirectory() as tmp:
        sizes = _size_cases(Path(tmp), args.quick, args.repeat)
        reference_s = None
        if not args.no_reference:
            reference_s = _reference(next(row for row in sizes if row["name"] == "1M steps"))
        sweep = _width_sweep(Path(tmp), (7, 100, 1_000, 10_000), args.repeat)
    help_s = _help_seconds(args.repeat)
    print(f"calibra --help: median {help_s:.3f} s")
    print(f"end: {_load()}")
    if args.quick:
        print("(--quick: size cases are 10x smaller than the targets name)")
    print("\ntargets (issue #13):")
    for name, value, passed in _targets(sizes, sweep, reference_s, help_s):
        print(f"  {'PASS' if passed else 'MISS'}  {name:<52} {value}")


if __name__ == "__main__":
    main()
