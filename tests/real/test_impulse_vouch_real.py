"""so101_record_test rounded to whole degrees: its injected impulses are found (issue #11).

The bench's cell (``benchmarks/bench_detection.py``, quantize_1, three injections per kind)
measured ``small_jerk_spikes`` recall 0.33 while the suspects rule's dataset fast step was
the median of all four episodes' 95th-percentile steps, [2, 2, 3, 6] degrees, the faulted
episode's own 6 (its impulses) included: 2.5, vouching for 6-degree impulses at 2.40x. The
other three episodes' median is 2 (3.0x), so the impulses are found.
"""

from __future__ import annotations

import pytest

from benchmarks import bench_detection as bench
from tests.conftest import shared_dataset

pytestmark = pytest.mark.real_data


def test_impulses_in_a_four_episode_dataset_rounded_to_whole_degrees():
    shared_dataset(bench.DATASETS["so101_record_test"][0])  # skip (or fail under CI) if absent
    batch = bench.load("so101_record_test")
    units = bench.DATASETS["so101_record_test"][1]
    base, _ = bench._verdicts(bench._identity(batch, None, units).batch)
    row = bench.run_cell(batch, base, "quantize_1", units, per_kind=3, watch=False)
    for kind in ("small_jerk_spikes", "jerk_spikes"):
        assert row["recall"][kind] >= bench.TARGETS["recall"], (kind, row["misses"])
    assert row["clean_change_pp"] <= bench.TARGETS["clean_change_pp"], row
    assert row["untouched_change_pct"] <= bench.TARGETS["untouched_change_pct"], row
