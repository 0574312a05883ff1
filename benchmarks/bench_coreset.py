"""Benchmark coreset orders on clustered synthetic features (16-D, 20 clusters).

Run ``python -m benchmarks.bench_coreset [--quick | --large-only]``. The baseline, a plain
one-point-at-a-time numpy farthest-point loop, is measured in the same run. In ``--quick`` mode
it runs only the first ``BASELINE_PREFIX`` picks and is extrapolated linearly in k (each pick
costs the same O(n·d)); full mode runs it to k. The machine may be shared: the load average is
printed at start and end, CPU seconds (all threads) beside wall seconds, and every time is also
given as a ratio to the in-run baseline. ``r30``/``r10``: covering radius of the approximate
prefix over the exact one at 30 % and 10 % kept (issue #3 budget: ≤ 1.10).
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

from calibra_engine.coreset.select import (
    approximate_greedy_permutation,
    facility_location_order,
    greedy_permutation,
    kcenter_radius,
)

KEEP_RATE = 0.3
BASELINE_PREFIX = 2_000


def clustered_features(n: int, *, d: int = 16, n_clusters: int = 20, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centers = rng.normal(0.0, 4.0, (n_clusters, d))
    scales = rng.uniform(0.3, 1.5, n_clusters)
    label = rng.integers(0, n_clusters, n)
    features = centers[label] + rng.normal(0.0, 1.0, (n, d)) * scales[label, None]
    return (features - features.mean(0)) / features.std(0)


def baseline_seconds(features: np.ndarray, n_select: int, *, n_picks: int) -> float:
    """Time the plain loop for ``n_picks`` picks and scale to ``n_select`` picks."""
    started = time.perf_counter()
    min_sq = ((features - features[0]) ** 2).sum(1)
    for _ in range(n_picks - 1):
        pick = int(min_sq.argmax())
        np.minimum(min_sq, ((features - features[pick]) ** 2).sum(1), out=min_sq)
    return (time.perf_counter() - started) * n_select / n_picks


def timed(call):
    started = time.perf_counter()
    result = call()
    return result, time.perf_counter() - started


def timed_cpu(call):
    """Return ``(result, wall_s, cpu_s)``; cpu_s sums all threads of this process."""
    cpu_started = time.process_time()
    result, wall_s = timed(call)
    return result, wall_s, time.process_time() - cpu_started


def load_average() -> str:
    return "load average " + ", ".join(f"{value:.2f}" for value in os.getloadavg())


def large_run() -> None:
    """Issue #3 target: 500,000 x 16-D, 30 % kept, ≤ 15 s; peak RSS of this phase."""
    n, k = 500_000, 150_000
    features = clustered_features(n)
    approx, approx_s, approx_cpu_s = timed_cpu(
        lambda: approximate_greedy_permutation(features, n_select=k)
    )
    assert np.unique(approx.order).size == k
    base_s = baseline_seconds(features, k, n_picks=200)
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"approx {n:,} x 16-D, k={k:,}: {approx_s:.2f} s wall, {approx_cpu_s:.2f} s CPU "
        f"(plain loop extrapolated {base_s:.0f} s, {base_s / approx_s:.0f}x); radius bound "
        f"{approx.radius[-1]:.3f}; peak RSS {peak_mib:.0f} MiB "
        f"(features {features.nbytes / 2**20:.0f} MiB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="extrapolate the baseline, skip 500k")
    parser.add_argument("--large-only", action="store_true", help="only the 500k approx run")
    args = parser.parse_args()
    print(load_average())
    if args.large_only:
        large_run()
        print(load_average())
        return
    sizes = [20_000, 50_000] if args.quick else [20_000, 50_000, 100_000]
    mode = f"extrapolated from {BASELINE_PREFIX} picks" if args.quick else "measured to k"
    print(f"keep rate {KEEP_RATE}; baseline {mode}")
    header = ("N", "k", "exact_s", "base_s", "speedup", "approx_s", "apx_cpu", "r30", "r10")
    print(" ".join(f"{name:>8}" for name in header))
    for n in sizes:
        print(size_row(n, quick=args.quick))
    if not args.quick:
        large_run()
    features = clustered_features(50_000)
    _order, fl_s = timed(lambda: facility_location_order(features, n_select=15_000))
    print(f"facility location 50,000 x 16-D, k=15,000, 15-NN graph: {fl_s:.2f} s")
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak_mib:.0f} MiB")
    print(load_average())


def size_row(n: int, *, quick: bool) -> str:
    """One table row: exact, plain-loop baseline and approximate order at ``n`` rows."""
    features = clustered_features(n)
    k, k_small = int(KEEP_RATE * n), n // 10
    exact, exact_s = timed(lambda: greedy_permutation(features, start=0, n_select=k))
    base_s = baseline_seconds(features, k, n_picks=min(BASELINE_PREFIX, k) if quick else k)
    approx, approx_s, approx_cpu_s = timed_cpu(
        lambda: approximate_greedy_permutation(features, n_select=k, start=0)
    )
    r30 = kcenter_radius(features, approx.order) / exact.radius[-1]
    r10 = kcenter_radius(features, approx.order[:k_small]) / exact.radius[k_small - 1]
    return (
        f"{n:>8} {k:>8} {exact_s:>8.2f} {base_s:>8.2f} {base_s / exact_s:>7.1f}x "
        f"{approx_s:>8.2f} {approx_cpu_s:>8.2f} {r30:>8.4f} {r10:>8.4f}"
    )


if __name__ == "__main__":
    main()
