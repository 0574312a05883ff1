import json

import numpy as np
import pytest

from calibra_engine.watch.stream import RawEpisode, StreamMetrics, StreamScorer, parse_stream_line
from tests.watch.session import FPS, faulty_episode, smooth_episode


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("not json", "not valid JSON"),
        ("[1, 2]", "expected a JSON object; found a list"),
        ('{"foo": 1}', "expected a 'metrics' object or an 'action' array; found keys ['foo']"),
        (
            '{"metrics": {"jerk_spike_rate": "0.08"}}',
            "metric 'jerk_spike_rate' must be a number or null; found a string '0.08'",
        ),
        ('{"metrics": {"jerk_spike_rate": true}}', "found a boolean True"),
        ('{"metrics": [1]}', "field 'metrics' must be an object"),
        (
            '{"episode_index": "7", "metrics": {}}',
            "field 'episode_index' must be a non-negative integer; found '7'",
        ),
        (
            '{"action": [["a", "b"]], "fps_hz": 30}',
            "field 'action' must hold only numbers; found strings",
        ),
        ('{"action": [[1, 2], [3]], "fps_hz": 30}', "field 'action' must be rectangular"),
        ('{"action": [[1], [2]]}', "needs 'timestamp_s'"),
        (
            '{"action": [[1], [2]], "timestamp_s": [0.0]}',
            "'timestamp_s' has 1 values; expected one per action row (2)",
        ),
        (
            '{"action": [[1], [2]], "timestamp_s": ["0", "1"]}',
            "field 'timestamp_s' must hold only numbers",
        ),
    ],
)
def test_bad_lines_say_what_is_wrong(line, expected):
    problem = parse_stream_line(line)
    assert isinstance(problem, str)
    assert expected in problem


def test_parse_both_schemas():
    assert parse_stream_line("   \n") is None
    metrics = parse_stream_line(
        '{"episode_index": 3, "metrics": {"n_missing_steps": 14, "x": null}}'
    )
    assert isinstance(metrics, StreamMetrics)
    assert metrics.episode_index == 3
    assert metrics.metrics["n_missing_steps"] == 14.0
    assert np.isnan(metrics.metrics["x"])
    raw = parse_stream_line('{"action": [1, 2, 3], "fps_hz": 10}')
    assert isinstance(raw, RawEpisode)
    assert raw.action.shape == (3, 1)
    np.testing.assert_allclose(raw.timestamp_s, [0.0, 0.1, 0.2])


def test_stream_survives_garbage_and_scores_the_rest():
    scorer = StreamScorer()
    lines = [
        '{"episode_index": 12, "metrics": {"jerk_spike_rate": 0.084, "length": 300}}',
        "garbage {",
        '{"metrics": {"jerk_spike_rate": "high"}}',
        '{"metrics": {"n_missing_steps": 14}}',
        '{"metrics": {"jerk_spike_rate": 0.0, "n_missing_steps": 0}}',
    ]
    out = [scorer.feed(text, line_number=n) for n, text in enumerate(lines, start=1)]
    # jerk_spike_rate 0.084 > fail_threshold 0.02 -> FAIL with the claim's advice
    assert out[0].line.startswith(
        "ep 12  FAIL  RE-RECORD: move more smoothly \u2014 8.4% of steps are jerk spikes (limit 2.0%)"
    )
    assert out[1].startswith("stream line 2: not valid JSON")
    assert out[2] == (
        "stream line 3: metric 'jerk_spike_rate' must be a number or null; found a string "
        "'high'; line skipped"
    )
    # no episode_index: one more than the last (12) -> 13; 14 missing steps > 2 -> WARN
    assert out[3].episode_index == 13
    assert out[3].verdict == "WARN"
    assert "14 steps dropped \u2014 check the camera/USB bandwidth" in out[3].line
    assert out[4].verdict == "PASS"
    summary = scorer.scorer.summary()
    assert summary.n_episodes == 3
    assert summary.verdict_counts == {"PASS": 1, "WARN": 1, "FAIL": 1}
    assert summary.jerk_spike_rate == pytest.approx(0.042)  # mean of 0.084 and 0.0


def test_raw_stream_episodes_are_scored_against_the_stream_so_far():
    scorer = StreamScorer()
    for seed in range(6):
        action = smooth_episode(seed)
        text = json.dumps({"action": action.tolist(), "fps_hz": FPS})
        assert scorer.feed(text, line_number=seed + 1).verdict == "PASS"
    action, timestamp_s = faulty_episode("dropped_frames", seed=7)
    text = json.dumps({"action": action.tolist(), "timestamp_s": timestamp_s.tolist()})
    scored = scorer.feed(text, line_number=7)
    assert scored.episode_index == 6
    assert scored.values["n_missing_steps"] >= 5  # faultinject drops 5..15 steps
    assert any(f.kind == "dropped_frames" for f in scored.result.flags)
