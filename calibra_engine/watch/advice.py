"""Operator feedback: one line per scored episode, and the running summary line.

The advice text is the :class:`~calibra_engine.reports.Flag` ``message`` that the audit fills
from each claim's ``advice`` template (``claims/*.json``); this module only orders the
messages, adds *where* in the episode a localized fault is (``at 3.1 s``), prefixes
``RE-RECORD:`` on a FAIL and appends the key numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.verdicts import fill_advice
from calibra_engine.reports import EpisodeResult, Flag

__all__ = ["fill_advice", "operator_line", "summary_line"]

# flag kinds whose step range is worth a time stamp in the advice
LOCATED_KINDS = frozenset(
    {"dropped_frames", "frozen_block", "zeroed_block", "non_monotonic_timestamps", "non_finite"}
)
_DASH = " \u2014 "


def _located(flag: Flag, timestamp_s: NDArray[np.float64] | None, dt_s: float | None) -> str:
    message = flag.message
    if flag.kind not in LOCATED_KINDS or not flag.steps or " at " in message:
        return message
    start = int(flag.steps[0][0])
    if timestamp_s is not None and 0 <= start < timestamp_s.size:
        at_s = float(timestamp_s[start] - timestamp_s[0])
    elif dt_s is not None:
        at_s = start * dt_s
    else:
        return message
    where = f" at {at_s:.1f} s"
    if _DASH in message:
        head, tail = message.split(_DASH, 1)
        return f"{head}{where}{_DASH}{tail}"
    return message + where


def _key_numbers(result: EpisodeResult, values: Mapping[str, float]) -> str:
    parts = [f"{result.length} steps"] if result.length > 0 else []
    duration_s = values.get("duration_s", math.nan)
    if math.isfinite(duration_s):
        parts.append(f"{duration_s:.1f} s")
    spike_rate = values.get("jerk_spike_rate", math.nan)
    if math.isfinite(spike_rate):
        parts.append(f"jerk spikes {spike_rate:.1%}")
    missing = values.get("n_missing_steps", math.nan)
    if math.isfinite(missing):
        parts.append(f"{missing:.0f} dropped")
    return ", ".join(parts)


def operator_line(
    label: str,
    result: EpisodeResult,
    values: Mapping[str, float],
    *,
    timestamp_s: NDArray[np.float64] | None = None,
    dt_s: float | None = None,
) -> str:
    """``ep 12  FAIL  RE-RECORD: move more smoothly — 8.4% ... (limit 2.0%)  [300 steps, ...]``.

    Parameters
    ----------
    label : str
        How the operator knows the episode (``ep 12``).
    result : EpisodeResult
        Verdict and flags (most severe first).
    values : mapping of str to float
        The episode's per-episode metrics.
    timestamp_s : ndarray of shape (n_steps,), optional
        The episode's timestamps, to say when a localized fault happened.
    dt_s : float, optional
        Nominal step interval, used when ``timestamp_s`` is not given.
    """
    numbers = _key_numbers(result, values)
    if result.verdict == "PASS" or not result.flags:
        return f"{label:<6} {result.verdict:<4}  ok  [{numbers}]"
    messages = [_located(flag, timestamp_s, dt_s) for flag in result.flags]
    if result.verdict == "FAIL" and not messages[0].startswith("RE-RECORD"):
        messages[0] = f"RE-RECORD: {messages[0]}"
    return f"{label:<6} {result.verdict:<4}  {'; '.join(messages)}  [{numbers}]"


def summary_line(
    n_episodes: int,
    counts: Mapping[str, int],
    spike_rate: float,
    spike_rate_ci95: tuple[float, float],
) -> str:
    """``12 episodes: 9 PASS, 2 WARN, 1 FAIL; jerk spike rate 0.31% (95% CI 0.05%-0.72%)``."""
    low, high = spike_rate_ci95
    rate = "n/a" if not math.isfinite(spike_rate) else f"{spike_rate:.2%}"
    interval = (
        ""
        if not (math.isfinite(low) and math.isfinite(high))
        else (f" (95% CI {low:.2%}-{high:.2%})")
    )
    return (
        f"{n_episodes} episodes: {counts.get('PASS', 0)} PASS, {counts.get('WARN', 0)} WARN, "
        f"{counts.get('FAIL', 0)} FAIL; jerk spike rate so far {rate}{interval}"
    )
