"""Duplicates as groups: connected components of the duplicate relation, best member kept."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from calibra_engine.audit import audit_batch
from calibra_engine.audit.duplicates import (
    DuplicateLinks,
    connected_labels,
    group_duplicates,
    near_radius,
)
from calibra_engine.claims import load_claims
from calibra_engine.formats.detect import load_dataset

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
CLAIMS = load_claims()


def _links(pairs, distance, exact_root, n):
    return DuplicateLinks(
        np.asarray(pairs, np.int64).reshape(-1, 2),
        np.asarray(distance, np.float64),
        np.asarray(exact_root, np.int64),
        np.full(n, np.nan),
    )


def test_groups_are_connected_components_keeping_the_least_flagged_member():
    # 0-1-2 a chain (0 and 2 are not linked directly), 3=4 bit-identical, 5 alone
    links = _links([(0, 1), (1, 2), (3, 4)], [0.01, 0.015, 0.0], [0, 1, 2, 3, 3, 5], 6)
    badness = np.array([2_000_001, 1, 0, 0, 0, 0])  # 0 has a FAIL flag, 1 a WARN
    found = group_duplicates(links, badness, np.arange(10, 16))
    assert [(g.kept, g.members) for g in found.groups] == [(12, (10, 11, 12)), (13, (13, 14))]
    assert [g.distance for g in found.groups] == [0.015, 0.0]
    assert found.kept_index.tolist() == [12, 12, -1, -1, 13, -1]
    assert found.is_exact.tolist() == [False, False, False, False, True, False]
    assert found.link_distance.tolist() == [0.01, 0.01, np.inf, np.inf, 0.0, np.inf]


def test_ties_keep_the_lower_position():
    links = _links([(1, 2), (0, 2)], [0.0, 0.0], [0, 0, 0], 3)
    found = group_duplicates(links, np.zeros(3, np.int64), np.array([7, 8, 9]))
    assert found.kept_index.tolist() == [-1, 7, 7]
    assert found.is_exact.tolist() == [False, True, True]


def test_when_the_copy_comes_first_the_clean_original_is_kept():
    # demo episode 37 is a noisy near-copy of clean episode 3: put the copy first and give it
    # a clock gap of 5 frames (timestamps only, so its action fingerprint is unchanged)
    batch = load_dataset(DEMO)
    order = np.r_[37, np.delete(np.arange(batch.n_episodes), 37)]
    moved = replace(batch.select(order), episode_index=np.asarray(batch.episode_index)[order])
    timestamp_s = np.array(moved.timestamp_s)
    rows = moved.episode_rows(0)
    timestamp_s[rows.start + 50 : rows.stop] += 5 / moved.fps_hz
    moved = replace(moved, timestamp_s=timestamp_s)
    report = audit_batch(moved, claims=CLAIMS, n_resamples=10)
    by_index = {e.episode_index: e for e in report.episodes}
    assert by_index[3].verdict == "PASS"
    assert {f.kind for f in by_index[37].flags} == {"near_duplicate", "dropped_frames"}
    (flag,) = [f for f in by_index[37].flags if f.kind == "near_duplicate"]
    assert flag.duplicate_of == 3
    assert flag.message.startswith("near-copy of episode 3 ")
    assert flag.to_dict()["duplicate_of"] == 3
    groups = report.to_dict()["duplicate_groups"]
    assert {"kept": 3, "members": [37, 3]} in [
        {k: g[k] for k in ("kept", "members")} for g in groups
    ]
    assert report.per_episode["is_duplicate"][0] == 1.0  # position 0 is episode 37
    assert report.per_episode["is_duplicate"][order.tolist().index(3)] == 0.0
    # without the gap the two tie on their other flags and the lower position (37) is kept
    tied = audit_batch(
        replace(moved, timestamp_s=np.asarray(batch.select(order).timestamp_s)), n_resamples=10
    )
    assert (37, (37, 3)) in [(g.kept, g.members) for g in tied.duplicate_groups]


def test_the_search_radius_is_the_claim_threshold():
    assert near_radius(CLAIMS) == CLAIMS.for_metric("near_duplicate_distance").threshold
    batch = load_dataset(DEMO)
    report = audit_batch(batch, claims=CLAIMS, n_resamples=10)
    distance = report.per_episode["near_duplicate_distance"]
    assert np.all(distance[np.isfinite(distance)] < near_radius(CLAIMS))
    assert report.per_episode["is_duplicate"].sum() == sum(
        len(g.members) - 1 for g in report.duplicate_groups
    )


def test_the_terminal_names_the_groups(capsys):
    from calibra_engine.cli import main

    assert main(["audit", str(DEMO)]) == 0
    out = " ".join(capsys.readouterr().out.split())  # undo rich's line wrapping
    assert "duplicates: 2 groups — keep 3, drop 37 (distance 0.005); keep 10, drop 41" in out


def test_the_markdown_report_names_the_groups():
    report = audit_batch(load_dataset(DEMO), claims=CLAIMS, n_resamples=10)
    text = report.to_markdown()
    assert "- duplicate group: keep 3, drop 37 (distance 0.005)" in text
    assert "- duplicate group: keep 10, drop 41 (distance 0.000)" in text


@given(st.integers(1, 40), st.lists(st.tuples(st.integers(0, 39), st.integers(0, 39))))
def test_connected_labels_partition_like_scipy(n_nodes, edges):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = np.array([(a % n_nodes, b % n_nodes) for a, b in edges], np.int64).reshape(-1, 2)
    label = connected_labels(n_nodes, pairs[:, 0], pairs[:, 1])
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (n_nodes, n_nodes))
    _, expected = connected_components(graph, directed=False)
    same = label[:, None] == label[None, :]
    np.testing.assert_array_equal(same, expected[:, None] == expected[None, :])
    assert (label[label] == label).all()  # each label is a member of its component


def test_verdicts_made_before_the_duplicate_search_change_only_for_the_duplicates():
    from calibra_engine.audit.duplicates import batch_links
    from calibra_engine.audit.episode_metrics import compute_episode_metrics
    from calibra_engine.audit.reference import measure_reference
    from calibra_engine.audit.scoring import score_before_duplicates, score_episodes

    batch = load_dataset(DEMO)
    reference = measure_reference(batch)
    links = batch_links(batch, reference.scales, CLAIMS)
    index = np.asarray(batch.episode_index)

    def scored(early: bool):
        metrics = compute_episode_metrics(batch, reference=reference, claims=CLAIMS)
        first = score_before_duplicates(batch, metrics, CLAIMS) if early else None
        out = score_episodes(
            batch, metrics, CLAIMS, assign=lambda r: group_duplicates(links, r, index), first=first
        )
        return out, first

    late, _ = scored(early=False)
    early, first = scored(early=True)
    assert early.episodes == late.episodes and early.groups == late.groups
    assert early.values.keys() == late.values.keys()
    for name, values in late.values.items():
        np.testing.assert_array_equal(early.values[name], values)
    pairs = enumerate(zip(first.episodes, early.episodes, strict=True))
    changed = [i for i, (a, b) in pairs if a != b]
    duplicates = np.flatnonzero(early.values["is_duplicate"] > 0).tolist()
    assert changed == duplicates and duplicates  # the demo holds copies
