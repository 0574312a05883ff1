"""Streaming (chunked) audits against the in-memory audit, chunk planning and budgets."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.audit.chunk_scoring import measure_context, score_chunk
from calibra_engine.audit.distributed import summary_from_bytes, summary_to_bytes
from calibra_engine.audit.streaming import (
    BatchSource,
    audit_streaming,
    chunk_bounds,
    open_source,
    parse_memory,
    reference_positions,
)
from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.claims import load_claims
from calibra_engine.cli import main
from calibra_engine.errors import DatasetError, OptionError
from calibra_engine.formats.lerobot.chunks import plan_lerobot
from calibra_engine.formats.lerobot.read import load_lerobot
from tests.fault_injector import inject_faults, plan_injections
from tests.formats.lerobot_fixtures import write_lerobot_v3, write_lerobot_v21

DEMO = Path(__file__).resolve().parents[1] / "assets" / "demo"
CLAIMS = load_claims()


def random_walks(n_episodes: int, *, seed: int = 0, n_dims: int = 4) -> EpisodeBatch:
    """Smooth random-walk episodes of 60..140 steps at 30 Hz, each starting at 0."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(60, 140, n_episodes)
    offsets = offsets_from_lengths(lengths)
    velocity = rng.normal(0, 0.01, (int(offsets[-1]), n_dims))
    action = np.cumsum(velocity, axis=0)
    action -= np.repeat(action[offsets[:-1]], lengths, axis=0)
    step = np.arange(int(offsets[-1])) - np.repeat(offsets[:-1], lengths)
    return EpisodeBatch(
        action=action.astype(np.float32),
        state=(action + rng.normal(0, 1e-3, action.shape)).astype(np.float32),
        timestamp_s=step / 30.0,
        offsets=offsets,
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )


def assert_same_per_episode(a, b) -> None:
    """Equal verdicts and flag kinds, values equal up to float32 fingerprint rounding."""
    np.testing.assert_array_equal(a.verdicts, b.verdicts)
    assert [[f.kind for f in e.flags] for e in a.episodes] == [
        [f.kind for f in e.flags] for e in b.episodes
    ]
    assert set(a.per_episode) == set(b.per_episode)
    for name in a.per_episode:
        np.testing.assert_allclose(
            a.per_episode[name], b.per_episode[name], rtol=1e-6, atol=1e-9, err_msg=name
        )


@pytest.mark.parametrize(
    ("text", "expected"),
    [("2GB", 2 * 10**9), ("512mb", 512 * 10**6), ("1.5GiB", 3 * 2**29), ("100", 100), (7, 7)],
)
def test_parse_memory(text, expected):
    assert parse_memory(text) == expected


def test_parse_memory_rejects_words():
    with pytest.raises(OptionError, match=r"expected a memory size like 2GB.*'lots'"):
        parse_memory("lots")


def test_chunk_bounds_hold_whole_episodes():
    # lengths 3,4 fill 7 steps; 5,2 fill 7; a 10-step episode gets a chunk of its own
    np.testing.assert_array_equal(chunk_bounds(np.array([3, 4, 5, 2]), max_steps=7), [0, 2, 4])
    np.testing.assert_array_equal(chunk_bounds(np.array([10, 1, 1]), max_steps=5), [0, 1, 3])


def test_reference_positions_evenly_spaced_and_step_bounded():
    lengths = np.full(10, 100)
    np.testing.assert_array_equal(
        reference_positions(lengths, max_episodes=4, max_steps=10**6), [0, 3, 6, 9]
    )
    np.testing.assert_array_equal(
        reference_positions(lengths, max_episodes=20, max_steps=10**6), np.arange(10)
    )
    # 350 steps allow 3 episodes: linspace(0, 9, 3) -> 0, 4.5 -> 4 (round half even), 9
    np.testing.assert_array_equal(
        reference_positions(lengths, max_episodes=10, max_steps=350), [0, 4, 9]
    )


def test_lerobot_chunks_equal_the_in_memory_loader(tmp_path):
    rng = np.random.default_rng(3)
    actions = [rng.normal(size=(n, 3)).astype(np.float32) for n in (5, 9, 4, 7)]
    for writer, name in ((write_lerobot_v3, "v3"), (write_lerobot_v21, "v21")):
        options = {"episodes_per_file": 3} if name == "v3" else {}
        root = writer(tmp_path / name, actions, episode_indices=[2, 3, 7, 8], **options)
        whole, plan = load_lerobot(root), plan_lerobot(root)
        np.testing.assert_array_equal(plan.episode_lengths, [5, 9, 4, 7])
        first, rest = plan.read_range(0, 1), plan.read_range(1, 4)  # rest spans two v3 files
        np.testing.assert_array_equal(np.concatenate([first.action, rest.action]), whole.action)
        np.testing.assert_array_equal(rest.episode_index, [3, 7, 8])
        np.testing.assert_array_equal(rest.timestamp_s, whole.timestamp_s[5:])
        picked = plan.read_positions(np.array([1, 3]))
        np.testing.assert_array_equal(picked.action, whole.action[np.r_[5:14, 18:25]])


def test_interleaved_episodes_cannot_stream(tmp_path):
    actions = [np.zeros((4, 2), np.float32), np.ones((4, 2), np.float32)]
    root = write_lerobot_v3(tmp_path / "ds", actions, shuffle_seed=0)
    with pytest.raises(DatasetError, match="audit without --max-memory"):
        plan_lerobot(root)


def test_other_formats_cannot_stream(tmp_path):
    (tmp_path / "demo.hdf5").write_bytes(b"")  # detection looks at the name only
    with pytest.raises(OptionError, match=r"read LeRobot datasets; .*demo\.hdf5 is hdf5"):
        open_source(tmp_path / "demo.hdf5")


def test_demo_streamed_equals_in_memory_when_the_sample_holds_every_episode():
    # 9020 steps in chunks of <= 2000: 5 chunks; the 60-episode sample is the whole dataset
    whole = audit_batch(load_lerobot(DEMO), claims=CLAIMS)
    streamed = audit_streaming(
        open_source(DEMO), claims=CLAIMS, max_chunk_steps=2000, max_reference_steps=10**6
    )
    assert streamed.dataset["streaming"]["n_chunks"] == 5
    assert streamed.dataset["streaming"]["n_reference_episodes"] == 60
    assert_same_per_episode(whole, streamed)
    for name, summary in whole.metrics.items():
        assert streamed.metrics[name].value == pytest.approx(summary.value, rel=1e-6), name
    facts = dict(streamed.dataset)
    facts.pop("streaming")
    assert facts == whole.dataset


def test_duplicates_are_found_across_chunks():
    batch = random_walks(30, seed=1)
    lengths = batch.lengths.copy()
    action = np.array(batch.action)
    noise = np.random.default_rng(9).normal(0, 0.002, (lengths[3], action.shape[1]))
    rng_scale = np.percentile(action, 75, axis=0) - np.percentile(action, 25, axis=0)
    # episode 25 := exact copy of 2 (other chunk); 28 := episode 3 + 0.2%-of-range noise
    order = np.r_[np.arange(25), 2, 26, 27, 3, 29]
    copied = batch.select(order)
    action = np.array(copied.action)
    action[copied.episode_rows(28)] += (noise * rng_scale).astype(np.float32)
    batch = replace(copied, action=action, episode_index=np.arange(30))
    report = audit_streaming(BatchSource(batch), claims=CLAIMS, max_chunk_steps=800)
    assert report.dataset["streaming"]["n_chunks"] >= 3
    kinds = {e.episode_index: [f.kind for f in e.flags] for e in report.episodes}
    assert "exact_duplicate" in kinds[25]
    assert "near_duplicate" in kinds[28]
    assert report.per_episode["is_exact_duplicate"].sum() == 1
    assert report.per_episode["is_duplicate"][[25, 28]].tolist() == [1.0, 1.0]
    flag = next(f for f in report.episodes[25].flags if f.kind == "exact_duplicate")
    assert "episode 2" in flag.message


def test_sampled_reference_agrees_with_in_memory_for_99_percent():
    base = random_walks(400, seed=2)
    plan, twins = plan_injections(np.arange(20, 400), per_kind=2, rng=np.random.default_rng(4))
    batch = inject_faults(base, plan, twins).batch
    whole = audit_batch(batch, claims=CLAIMS)
    streamed = audit_streaming(
        BatchSource(batch),
        claims=CLAIMS,
        max_chunk_steps=8000,
        max_reference_episodes=100,
        max_reference_steps=10**6,
    )
    assert streamed.dataset["streaming"]["n_reference_episodes"] == 100
    assert streamed.dataset["streaming"]["n_chunks"] >= 5
    agreement = float((whole.verdicts == streamed.verdicts).mean())
    assert agreement >= 0.99, agreement  # measured: 399 of 400 (0.9975)


def test_chunk_summary_round_trips_through_bytes():
    batch = load_lerobot(DEMO)
    source = BatchSource(batch)
    context = measure_context(batch, CLAIMS)
    summary = score_chunk(source, 10, 30, context)
    again = summary_from_bytes(summary_to_bytes(summary))
    assert again.start == 10
    assert again.warnings == summary.warnings
    assert again.state_counts.shape == summary.state_counts.shape
    assert set(again.values) == set(summary.values)
    for name, values in summary.values.items():
        np.testing.assert_array_equal(again.values[name], values)
    for kind, ranges in summary.ranges.items():
        np.testing.assert_array_equal(again.ranges[kind].stop_step, ranges.stop_step)
    np.testing.assert_array_equal(again.content_hash, summary.content_hash)


def test_budget_too_small_for_the_episode_tables():
    with pytest.raises(OptionError, match="too small for 60 episodes"):
        audit_streaming(open_source(DEMO), claims=CLAIMS, max_memory_bytes=10**6)


def test_cli_max_memory_reports_streaming(capsys):
    assert main(["audit", str(DEMO), "--max-memory", "1.5GB", "--json"]) == 0
    streamed = json.loads(capsys.readouterr().out)
    assert main(["audit", str(DEMO), "--json"]) == 0
    whole = json.loads(capsys.readouterr().out)
    assert streamed["dataset"]["streaming"]["backend"] == "local"
    assert streamed["dataset"]["streaming"]["max_memory_bytes"] == 1_500_000_000
    assert streamed["summary"] == whole["summary"]
    assert [e["verdict"] for e in streamed["episodes"]] == [e["verdict"] for e in whole["episodes"]]


def test_cli_address_needs_ray_backend(capsys):
    assert main(["audit", str(DEMO), "--address", "auto"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err


def test_length_fence_is_measured_on_every_episode_even_with_a_sampled_reference():
    # 36 episodes of 100 steps, three of 140 (all in the 10-episode reference sample) and one
    # of 85 (not in it): over every length the fence is 100 and the 85-step one is short;
    # the sample's own quartiles would put the fence at 55
    n_episodes = 40
    picks = reference_positions(np.full(n_episodes, 100), max_episodes=10, max_steps=10**6)
    lengths = np.full(n_episodes, 100)
    lengths[picks[[1, 4, 7]]] = 140
    short = int(np.setdiff1d(np.arange(n_episodes), picks)[-1])
    lengths[short] = 85
    offsets = offsets_from_lengths(lengths)
    rng = np.random.default_rng(3)
    action = np.cumsum(rng.normal(0, 0.01, (int(offsets[-1]), 4)), axis=0).astype(np.float32)
    step = np.arange(int(offsets[-1])) - np.repeat(offsets[:-1], lengths)
    batch = EpisodeBatch(
        action=action,
        state=None,
        timestamp_s=step / 30.0,
        offsets=offsets,
        episode_index=np.arange(n_episodes),
        fps_hz=30.0,
    )
    whole = audit_batch(batch, claims=CLAIMS)
    streamed = audit_streaming(
        BatchSource(batch),
        claims=CLAIMS,
        max_chunk_steps=1000,
        max_reference_episodes=10,
        max_reference_steps=10**6,
    )
    assert streamed.dataset["streaming"]["n_reference_episodes"] == 10
    assert whole.per_episode["short_episode"][short] == 1.0
    np.testing.assert_array_equal(
        streamed.per_episode["short_episode"], whole.per_episode["short_episode"]
    )
