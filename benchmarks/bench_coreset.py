"""Benchmark coreset orders on clustered synthetic features (16-D, 20 clusters).

Run ``python -m benchmarks.bench_coreset [--quick]``. The baseline, a plain one-point-at-a-time
numpy farthest-point loop, is measured in the same run. In ``--quick`` mode it runs only the
first ``BASELINE_PREFIX`` picks and is extrapolated linearly in k (each pick costs the same
O(n·d)); full mode runs it to k.
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="extrapolate the baseline, skip 500k")
    args = parser.parse_args()
    sizes = [20_000, 50_000] if args.quick else [20_000, 50_000, 100_000]
    print(
        f"keep rate {KEEP_RATE}; baseline {'extrapolated from ' + str(BASELINE_PREFIX) + ' picks' if args.quick else 'measured to k'}"
    )
    print(
        f"{'N':>8} {'k':>7} {'exact_s':>8} {'base_s':>8} {'speedup':>8} {'approx_s':>8} {'r_ratio':>8}"
    )
    for n in sizes:
        features = clustered_features(n)
        k = int(KEEP_RATE * n)
        exact, exact_s = timed(lambda: greedy_permutation(features, start=0, n_select=k))  # noqa: B023
        picks = min(BASELINE_PREFIX, k) if args.quick else k
        base_s = baseline_seconds(features, k, n_picks=picks)
        approx, approx_s = timed(
            lambda: approximate_greedy_permutation(features, n_select=k, start=0)  # noqa: B023
        )
        ratio = kcenter_radius(features, approx.order) / exact.radius[-1]
        print(
            f"{n:>8} {k:>7} {exact_s:>8.2f} {base_s:>8.2f} {base_s / exact_s:>7.1f}x {approx_s:>8.2f} {ratio:>8.4f}"
        )
    if not args.quick:
        features = clustered_features(500_000)
        approx, approx_s = timed(lambda: approximate_greedy_permutation(features, n_select=150_000))
        assert np.unique(approx.order).size == 150_000
        print(
            f"approx 500,000 x 16-D, k=150,000: {approx_s:.2f} s (radius bound {approx.radius[-1]:.3f})"
        )
    features = clustered_features(50_000)
    _order, fl_s = timed(lambda: facility_location_order(features, n_select=15_000))
    print(f"facility location 50,000 x 16-D, k=15,000, 15-NN graph: {fl_s:.2f} s")
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
