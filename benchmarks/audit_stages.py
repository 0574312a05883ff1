"""Where an audit spends its time and memory: one table per dataset, stage by stage.

    python -m benchmarks.audit_stages [--quick] [--only NAME] [--path DATASET ...]

Each dataset (the cases of ``bench_audit``: 1M steps, 100,000 x 20, 200 x 1,000 x 100-D,
wide 4 x 60 at 1,000-D and 10,000-D) is written once and profiled in a fresh process that
runs the stages of ``audit_batch`` one after the other, each once: imports, load, reference
scales (``measure_reference``), the per-episode kernels (``compute_episode_metrics``), the
duplicate search (``batch_links``), verdicts and flags, the bootstrap of the episode means,
the coverage summaries (entropy, PCA) and the JSON report. Every row gives
the stage's wall seconds and the process's peak RSS after it (``ru_maxrss``), so the
growth from one row to the next is what that stage added. ``--path`` profiles datasets
already on disk instead (e.g. the same files from two checkouts, for a before/after table).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STAGES = """
import resource, sys, time
start = time.perf_counter()
rows = []
def mark(name):
    global start
    now = time.perf_counter()
    rows.append((name, now - start, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
    start = now
import numpy as np
from calibra_engine.audit import coverage_summary, run
from calibra_engine.audit.dataset_metrics import summarize_episode_values
from calibra_engine.audit.duplicates import batch_links, group_duplicates, novelty
from calibra_engine.audit.episode_metrics import compute_episode_metrics
from calibra_engine.audit.reference import measure_reference
from calibra_engine.audit.scoring import score_episodes
from calibra_engine.claims import load_claims
from calibra_engine.claims.evidence import claim_confidences
from calibra_engine.formats import load_dataset
from calibra_engine.metrics.coverage import marginal_histograms
from calibra_engine.reports import DiagnosticReport
mark("imports")
batch = load_dataset(sys.argv[1]); mark("load")
claims = load_claims(); mark("claims")
ref = measure_reference(batch); mark("reference scales")
metrics = compute_episode_metrics(batch, reference=ref, claims=claims)
mark("per-episode kernels")
links = batch_links(batch, ref.scales, claims)
metrics.values["novelty"] = novelty(links.nearest_distance); mark("duplicates (+ scipy import)")
index = np.asarray(batch.episode_index)
scored = score_episodes(batch, metrics, claims, confidences=claim_confidences(claims),
    assign=lambda rank: group_duplicates(links, rank, index))
mark("verdicts + flags")
summaries = summarize_episode_values(scored.values); mark("bootstrap: episode means")
for column in ("action", "state"):
    counts = marginal_histograms(batch, column=column).counts
    summaries[column] = coverage_summary.entropy_summary(counts, column, n_resamples=1000, rng=0)
mark("coverage: entropy (+CI)")
summaries["pca"] = coverage_summary._pca(batch, ref.scales, 1000, 0); mark("coverage: PCA (+CI)")
report = DiagnosticReport(dataset=run.dataset_facts(batch), metrics=summaries,
    episodes=scored.episodes, per_episode=scored.values, seed=0, claims_used=[],
    calibra_version="bench", duplicate_groups=scored.groups)
text = report.to_json(); mark("report JSON")
for name, seconds, peak in rows:
    print(f"| {name} | {seconds:.3f} | {peak:.0f} |")
"""


WRITE = """
import sys
from pathlib import Path
from benchmarks.bench_audit import make_dataset
n_episodes, n_steps, n_dims = map(int, sys.argv[2:5])
make_dataset(Path(sys.argv[1]), n_episodes, n_steps, n_dims=n_dims, fault_rate=float(sys.argv[5]))
"""


def _python(script: str, *args: object) -> str:
    """stdout of ``script`` run in a fresh interpreter.

    This process stays small and writes no dataset itself: a child's peak RSS starts at
    its parent's RSS at fork.
    """
    out = subprocess.run(
        [sys.executable, "-c", script, *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    if out.returncode:
        raise RuntimeError(f"stage script failed:\n{out.stderr[-2000:]}")
    return out.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10x smaller size cases")
    parser.add_argument("--only", help="profile only the case whose name contains this")
    parser.add_argument(
        "--path", nargs="+", type=Path, help="profile these datasets instead (nothing written)"
    )
    args = parser.parse_args()
    if args.path:
        for path in args.path:
            table = _python(STAGES, path.resolve())
            print(f"\n{path}\n\n| stage | s | peak RSS MB |\n|---|---|---|\n{table}", flush=True)
        return
    scale = 10 if args.quick else 1
    cases = [
        ("1M steps (5,000 x 200 x 7-D)", 5_000 // scale, 200, 7, 0.05),
        ("100,000 x 20 x 7-D", 100_000 // scale, 20, 7, 0.05),
        ("200 x 1,000 x 100-D", 200 // scale, 1_000, 100, 0.05),
        ("wide 4 x 60 x 1,000-D", 4, 60, 1_000, 0.0),
        ("wide 4 x 60 x 10,000-D", 4, 60, 10_000, 0.0),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for name, n_episodes, n_steps, n_dims, fault_rate in cases:
            if args.only and args.only not in name:
                continue
            path = Path(tmp) / f"ds_{n_episodes}x{n_steps}x{n_dims}"
            _python(WRITE, path, n_episodes, n_steps, n_dims, fault_rate)
            table = _python(STAGES, path)
            print(f"\n{name}\n\n| stage | s | peak RSS MB |\n|---|---|---|\n{table}", flush=True)


if __name__ == "__main__":
    main()
