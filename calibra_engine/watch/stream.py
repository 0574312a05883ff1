"""``calibra watch --stream``: score episodes sent as JSON lines on stdin; bad lines never stop it.

Two schemas, one JSON object per line (docs/watch.md has examples):

- **metrics**, what a teleoperation program computes itself:
  ``{"episode_index": 12, "metrics": {"jerk_spike_rate": 0.084, "n_missing_steps": 14}}``.
  Values are numbers or null; metrics left out are not checked. The claims are evaluated on
  them exactly as the audit does (same thresholds, severities and advice text).
- **raw**, the episode's arrays: ``{"episode_index": 12, "action": [[...], ...],
  "timestamp_s": [...], "state": [[...], ...], "fps_hz": 30}`` (``state`` optional;
  ``timestamp_s`` may be left out when ``fps_hz`` is given). Scored like a saved episode,
  against the episodes streamed so far.

``episode_index`` is optional (default: one more than the last). A line that is not JSON,
not an object, of neither schema, or with a string / boolean / nested value where a number
belongs becomes a warning naming the line number and the field; the stream goes on.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet
from calibra_engine.errors import CalibraError
from calibra_engine.formats.detect import check_control, with_control
from calibra_engine.watch.advice import operator_line
from calibra_engine.watch.scorer import IncrementalScorer
from calibra_engine.watch.watcher import ScoredEpisode

__all__ = ["STREAM_SOURCE", "RawEpisode", "StreamMetrics", "StreamScorer", "parse_stream_line"]

STREAM_SOURCE = "<stdin>"


@dataclass(frozen=True)
class StreamMetrics:
    """A metrics line: per-episode metric values (NaN for null)."""

    episode_index: int | None
    metrics: dict[str, float]


@dataclass(frozen=True)
class RawEpisode:
    """A raw line: one episode's arrays."""

    episode_index: int | None
    action: NDArray[np.float64]
    timestamp_s: NDArray[np.float64]
    state: NDArray[np.float64] | None
    fps_hz: float | None


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _kind(value: object) -> str:
    return {str: "a string", bool: "a boolean", list: "a list", dict: "an object"}.get(
        type(value), type(value).__name__
    )


def _numbers(value: Any, name: str, ndim: int) -> NDArray[np.float64] | str:
    """A numeric array of rank ``ndim`` (1: (n,), 2: (n, d) or (n,) → (n, 1)), or the problem."""
    if not isinstance(value, list) or not value:
        return f"field '{name}' must be a non-empty list of numbers; found {_kind(value)}"
    try:
        array = np.asarray(value)
    except ValueError:
        return f"field '{name}' must be rectangular (every row the same length)"
    if array.dtype.kind not in "iuf" or array.dtype == object:
        return f"field '{name}' must hold only numbers; found {(array.dtype.kind == 'U' and 'strings') or 'other values'}"
    array = array.astype(np.float64)
    if ndim == 2 and array.ndim == 1:
        array = array[:, None]
    if array.ndim != ndim:
        return f"field '{name}' must have {ndim} dimension(s); found shape {array.shape}"
    return array


def _episode_index(record: dict) -> int | str | None:
    value = record.get("episode_index")
    if value is None:
        return None
    if not _is_number(value) or float(value) != int(value) or value < 0:
        return f"field 'episode_index' must be a non-negative integer; found {value!r}"
    return int(value)


def _parse_metrics(record: dict, index: int | None) -> StreamMetrics | str:
    metrics = record["metrics"]
    if not isinstance(metrics, dict):
        return f"field 'metrics' must be an object of metric name -> number; found {_kind(metrics)}"
    values = {}
    for name, value in metrics.items():
        if value is None:
            values[str(name)] = math.nan
        elif _is_number(value):
            values[str(name)] = float(value)
        else:
            return f"metric '{name}' must be a number or null; found {_kind(value)} {value!r}"
    return StreamMetrics(index, values)


def _parse_raw(record: dict, index: int | None) -> RawEpisode | str:
    action = _numbers(record["action"], "action", 2)
    if isinstance(action, str):
        return action
    fps_hz = record.get("fps_hz")
    if fps_hz is not None and (not _is_number(fps_hz) or fps_hz <= 0):
        return f"field 'fps_hz' must be a positive number; found {fps_hz!r}"
    if "timestamp_s" in record:
        timestamp_s = _numbers(record["timestamp_s"], "timestamp_s", 1)
        if isinstance(timestamp_s, str):
            return timestamp_s
    elif fps_hz is not None:
        timestamp_s = np.arange(action.shape[0]) / float(fps_hz)
    else:
        return "raw episode needs 'timestamp_s' (seconds per step) or 'fps_hz'"
    if timestamp_s.shape[0] != action.shape[0]:
        return (
            f"'timestamp_s' has {timestamp_s.shape[0]} values; expected one per action row "
            f"({action.shape[0]})"
        )
    state = None
    if record.get("state") is not None:
        state = _numbers(record["state"], "state", 2)
        if isinstance(state, str):
            return state
        if state.shape[0] != action.shape[0]:
            return f"'state' has {state.shape[0]} rows; expected {action.shape[0]} like 'action'"
    return RawEpisode(index, action, timestamp_s, state, None if fps_hz is None else float(fps_hz))


def parse_stream_line(text: str) -> StreamMetrics | RawEpisode | str | None:
    """Parse one stdin line: a record, a warning text (what is wrong), or None (blank line)."""
    if not text.strip():
        return None
    try:
        record = json.loads(text)
    except ValueError as err:
        return f"not valid JSON ({err})"
    if not isinstance(record, dict):
        return f"expected a JSON object; found {_kind(record)}"
    index = _episode_index(record)
    if isinstance(index, str):
        return index
    if "metrics" in record:
        return _parse_metrics(record, index)
    if "action" in record:
        return _parse_raw(record, index)
    return f"expected a 'metrics' object or an 'action' array; found keys {sorted(record)[:10]}"


class StreamScorer:
    """Scores stream lines; keeps the episodes streamed so far as the reference.

    Parameters
    ----------
    claims : ClaimSet, optional
    scorer : IncrementalScorer, optional
    policy : str, optional
        Recorded in each result.
    control : {"position", "delta", "velocity"} or None, default=None
        What the streamed actions command (``DatasetSource.control``; None: position).
    """

    def __init__(
        self,
        *,
        claims: ClaimSet | None = None,
        scorer: IncrementalScorer | None = None,
        policy: str | None = None,
        control: str | None = None,
    ) -> None:
        check_control(control)
        self.scorer = scorer or IncrementalScorer(claims=claims)
        self.policy = policy
        self.control = control
        self._next_index = 0

    def feed(self, text: str, *, line_number: int) -> ScoredEpisode | str | None:
        """Score one line: the scored episode, a warning naming the line, or None (blank)."""
        parsed = parse_stream_line(text)
        if parsed is None:
            return None
        if isinstance(parsed, str):
            return f"stream line {line_number}: {parsed}; line skipped"
        index = self._next_index if parsed.episode_index is None else parsed.episode_index
        self._next_index = index + 1
        saved_at_s = time.time()
        try:
            if isinstance(parsed, StreamMetrics):
                result, values, content = self._score_metrics(parsed, index, text)
            else:
                result, values, content = self._score_raw(parsed, index)
        except CalibraError as err:
            return f"stream line {line_number}: {err}; line skipped"
        line = operator_line(f"ep {index}", result, values)
        return ScoredEpisode(
            STREAM_SOURCE,
            index,
            result,
            values,
            content,
            line,
            saved_at_s,
            time.time(),
            self.policy,
        )

    def _score_raw(self, parsed: RawEpisode, index: int) -> tuple:
        n_steps = parsed.action.shape[0]
        batch = EpisodeBatch(
            action=parsed.action,
            state=parsed.state,
            timestamp_s=parsed.timestamp_s,
            offsets=np.array([0, n_steps]),
            episode_index=np.array([index]),
            fps_hz=parsed.fps_hz,
        )
        score = self.scorer.score(with_control(batch, self.control))[0]
        return score.result, score.values, score.content_hash

    def _score_metrics(self, parsed: StreamMetrics, index: int, text: str) -> tuple:
        from calibra_engine.audit.episode_metrics import EpisodeMetrics
        from calibra_engine.audit.verdicts import episode_verdicts

        claims = self.scorer.claims
        length = parsed.metrics.get("length", math.nan)
        n_steps = int(length) if math.isfinite(length) and length >= 1 else 1
        names = {c.metric for c in claims.claims} | {c.metric for c in claims.checks}
        values = {name: math.nan for name in names | {"idle_start_s", "idle_end_s"}}
        values.update(parsed.metrics)
        values["length"] = float(n_steps) if "length" in parsed.metrics else math.nan
        batch = EpisodeBatch(
            action=np.zeros((n_steps, 1), np.float32),
            state=None,
            timestamp_s=np.arange(n_steps, dtype=np.float64),
            offsets=np.array([0, n_steps]),
            episode_index=np.array([index]),
        )
        metrics = EpisodeMetrics(
            {k: np.array([v], dtype=np.float64) for k, v in values.items()},
            {},
            np.array([-1], np.int64),
            np.zeros((1, 1), bool),
        )
        result = episode_verdicts(batch, metrics, claims)[0]
        if "length" not in parsed.metrics:
            result = type(result)(index, 0, result.verdict, result.flags)
        self.scorer.record(result, parsed.metrics)
        digest = hashlib.sha1(json.dumps(parsed.metrics, sort_keys=True).encode()).hexdigest()
        return result, dict(parsed.metrics), digest[:16]
