"""One episode's traces in Rerun: grouped plots with spike markers and flag-range overlays.

Each group of :func:`inspector.trace_groups.group_dimensions` is one entity
(``episodes/<i>/action/<group>``, ``…/state/<group>``) with at most 8 named series, logged
with one ``send_columns`` call. On every action group the audit's findings are drawn on the
traces themselves, one legend entry per flag kind (not per joint):

- ``…/action/<group>/jerk_spikes``: a large magenta × at each jerk-spike step, on the line of
  the group's dimension whose third difference is the most extreme there (in units of that
  dimension's own median absolute third difference), i.e. on the joint that jumped;
- ``…/action/<group>/flag/<kind>``: a band of square markers above the traces over every step
  inside ``kind``'s flagged ranges, one band per kind, stacked.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.reports import DiagnosticReport, EpisodeResult
from inspector.trace_groups import TraceGroup, group_dimensions, short_names
from layouts.inspector import episode_root

__all__ = [
    "FLAG_STYLES",
    "SPIKE_COLOR",
    "STEP_TIMELINE",
    "TRACE_PALETTE",
    "flag_steps",
    "jerk_units",
    "log_episode",
    "range_kinds",
    "spike_scores",
    "trace_groups",
]

STEP_TIMELINE = "step"
# Tableau-10's first eight for the lines; the overlays use colours no line has
TRACE_PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
    ],
    dtype=np.uint8,
)
# saturated magenta reads on the viewer's light and dark themes; no line is magenta
SPIKE_COLOR = (255, 0, 255)
SPIKE_SIZE = 10.0
# a group shows a spike when its own jump is at least this share of the largest one there
SPIKE_SHARE = 0.5
# flag-range bands: (colour, marker) cycled per kind; none is a line colour
FLAG_STYLES = (
    ((188, 189, 34), "square"),
    ((23, 190, 207), "diamond"),
    ((90, 90, 90), "square"),
    ((205, 140, 0), "diamond"),
    ((0, 150, 110), "square"),
)
BAND_SIZE = 3.5
_BAND_GAP = 0.07  # of the group's value span, between the traces' top and each band


def trace_groups(batch: EpisodeBatch) -> dict[str, list[TraceGroup]]:
    """Plot groups of the action (``"action"``) and the state (``"state"``, if any)."""
    groups = {"action": group_dimensions(batch.action_names, batch.action.shape[1])}
    if batch.state is not None:
        groups["state"] = group_dimensions(batch.state_names, batch.state.shape[1])
    return groups


def flag_steps(result: EpisodeResult, kind: str) -> NDArray[np.int64]:
    """Every step inside ``kind``'s ranges, sorted, no repeats."""
    ranges = [r for f in result.flags if f.kind == kind for r in f.steps]
    if not ranges:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate([np.arange(a, b) for a, b in ranges]))


def jerk_units(values: NDArray) -> NDArray[np.float64]:
    """|third difference| of every column in units of its own median, (n_steps - 3, n_dims).

    Row ``i`` spans steps ``i … i+3``. Dividing by each column's median absolute third
    difference (its ordinary jerk) keeps a joint measured in large units from standing out by
    scale alone; NaN becomes 0.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] < 4:
        return np.zeros((0, values.shape[1]))
    third = np.abs(np.diff(values, n=3, axis=0))
    with np.errstate(all="ignore"):
        scale = np.nanmedian(third, axis=0) if third.size else np.ones(values.shape[1])
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    return np.nan_to_num(third / scale, nan=0.0)


def spike_scores(units: NDArray[np.float64], steps: NDArray[np.int64]) -> NDArray[np.float64]:
    """Largest jerk unit of each column in the window ending at each of ``steps``, (n, n_dims)."""
    if units.shape[0] == 0 or steps.size == 0:
        return np.zeros((steps.size, units.shape[1]))
    window = np.clip(steps[:, None] + np.arange(-3, 1), 0, units.shape[0] - 1)  # (n, 4)
    return units[window].max(axis=1)


def _send(
    rec: rr.RecordingStream, path: str, values: NDArray, steps: NDArray[np.int64], style
) -> None:
    rec.log(path, style, static=True)
    rec.send_columns(
        path,
        indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=steps)],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _log_group(
    rec: rr.RecordingStream, path: str, values: NDArray, names: list[str], steps: NDArray
) -> None:
    colors = TRACE_PALETTE[np.arange(len(names)) % len(TRACE_PALETTE)]
    style = rr.SeriesLines(names=short_names(names), colors=colors)
    _send(rec, path, values, steps, style)


def _overlays(
    rec: rr.RecordingStream,
    path: str,
    values: NDArray,
    result: EpisodeResult,
    kinds: list[str],
    spikes: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]],
) -> None:
    """Spike markers and flag bands of one action group.

    ``spikes`` = (steps, this group's scores (n, n_group_dims), every dimension's best score
    (n,)): a spike is marked on this group only where one of its dimensions jumped at least
    half as much as the episode's most extreme dimension did there, on that dimension's line.
    """
    n_steps = values.shape[0]
    steps, scores, best = spikes
    if steps.size and scores.size:
        dims = np.argmax(scores, axis=1)
        mine = scores[np.arange(steps.size), dims] >= SPIKE_SHARE * best
        if mine.any():
            style = rr.SeriesPoints(
                names=["jerk spike"], colors=[SPIKE_COLOR], markers=["cross"],
                marker_sizes=[SPIKE_SIZE],
            )  # fmt: skip
            at = steps[mine]
            _send(rec, f"{path}/jerk_spikes", values[at, dims[mine]], at, style)
    finite = values[np.isfinite(values)]
    top = float(finite.max()) if finite.size else 1.0
    span = float(np.ptp(finite)) if finite.size else 1.0
    span = span if span > 0 else max(abs(top), 1.0)
    for rank, kind in enumerate(kinds):
        steps = flag_steps(result, kind)
        steps = steps[steps < n_steps]
        if not steps.size:
            continue
        color, marker = FLAG_STYLES[rank % len(FLAG_STYLES)]
        style = rr.SeriesPoints(
            names=[kind], colors=[color], markers=[marker], marker_sizes=[BAND_SIZE]
        )
        level = top + span * _BAND_GAP * (rank + 1)
        _send(rec, f"{path}/flag/{kind}", np.full(steps.size, level), steps, style)


def _log_flag_events(rec: rr.RecordingStream, root: str, result: EpisodeResult) -> None:
    """A text event at the start of each flagged range (visible on the timeline)."""
    ranged = [f for f in result.flags if f.steps]
    if not ranged:
        return
    starts = np.array([r[0] for f in ranged for r in f.steps], dtype=np.int64)
    texts = [f"{f.kind} steps {a}–{b}: {f.message}" for f in ranged for a, b in f.steps]
    levels = ["ERROR" if f.severity == "FAIL" else "WARN" for f in ranged for _ in f.steps]
    rec.send_columns(
        f"{root}/flag_events",
        indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=starts)],
        columns=rr.TextLog.columns(text=texts, level=levels),
    )


def range_kinds(result: EpisodeResult) -> list[str]:
    """Flag kinds with step ranges drawn as bands (jerk spikes are markers instead)."""
    kinds = dict.fromkeys(f.kind for f in result.flags if f.steps)
    kinds.pop("jerk_spikes", None)
    return list(kinds)


def log_episode(
    rec: rr.RecordingStream, batch: EpisodeBatch, report: DiagnosticReport, position: int
) -> dict[str, str]:
    """Traces of the episode at ``position`` under ``episodes/<episode_index>``.

    Logs every action and state group (one ``send_columns`` each), the spike markers and
    flag bands on each action group, and the flag events, all on the ``step`` timeline.

    Returns
    -------
    dict of str to str
        Views this episode cannot fill (key ``state``), with the reason; pass it
        to :func:`layouts.inspector.inspector_blueprint` as ``notes``.
    """
    result = report.episodes[position]
    root = episode_root(result.episode_index)
    rows = batch.episode_rows(position)
    action = batch.action[rows]
    steps = np.arange(action.shape[0], dtype=np.int64)
    groups = trace_groups(batch)
    kinds = range_kinds(result)
    spike_steps = flag_steps(result, "jerk_spikes")
    spike_steps = spike_steps[spike_steps < action.shape[0]]
    scores = spike_scores(jerk_units(action), spike_steps)
    best = scores.max(axis=1) if scores.size else np.zeros(spike_steps.size)
    for group in groups["action"]:
        dims = list(group.dims)
        values = action[:, dims]
        names = [batch.action_names[d] for d in dims]
        _log_group(rec, f"{root}/action/{group.slug}", values, names, steps)
        spikes = (spike_steps, scores[:, dims], best)
        _overlays(rec, f"{root}/action/{group.slug}", values, result, kinds, spikes)
    notes: dict[str, str] = {}
    if batch.state is None:
        notes["state"] = "This dataset has no state channel, so there is no state trace."
    else:
        state = batch.state[rows]
        for group in groups["state"]:
            names = [batch.state_names[d] for d in group.dims]
            _log_group(rec, f"{root}/state/{group.slug}", state[:, list(group.dims)], names, steps)
    _log_flag_events(rec, root, result)
    return notes
