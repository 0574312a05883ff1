"""Rerun logging for the inspector: columnar (``send_columns``) traces, overview, embedding, log.

Every function takes the :class:`rerun.RecordingStream` to write to and logs with one call
per episode or per batch, never per step. Entity paths are those of :mod:`layouts.inspector`.
Per-episode views (overview, embedding) are static, so a retention change overwrites only
their ``class_ids`` component.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch
from calibra_engine.reports import DiagnosticReport, EpisodeResult
from inspector.classes import (
    SELECTION_CLASSES,
    VERDICT_CLASS_IDS,
    VERDICT_CLASSES,
)
from layouts.inspector import EMBEDDING_2D, EMBEDDING_3D, LOG, OVERVIEW, episode_root

__all__ = [
    "append_episode",
    "log_annotations",
    "log_embedding",
    "log_embedding_colors",
    "log_episode",
    "log_notes",
    "log_overview",
    "log_selection_classes",
    "log_verdict_log",
    "normalized_unit",
]

STEP_TIMELINE = "step"
# Tableau-10: one colour per dimension, shared by a trace and its spike markers
_PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    dtype=np.uint8,
)
_LEVEL = {"PASS": "INFO", "WARN": "WARN", "FAIL": "ERROR"}
_POINT_RADIUS = rr.Radius.ui_points(5.0)


def log_annotations(rec: rr.RecordingStream) -> None:
    """Static class ids → labels and colours for the embedding and the overview."""
    rec.log("embedding", rr.AnnotationContext(SELECTION_CLASSES), static=True)
    rec.log("overview", rr.AnnotationContext(VERDICT_CLASSES), static=True)


def log_notes(rec: rr.RecordingStream, notes: dict[str, str]) -> None:
    """One text document per view that cannot be drawn (``notes/<key>``), saying why."""
    for key, text in notes.items():
        rec.log(f"notes/{key}", rr.TextDocument(text), static=True)


def normalized_unit(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Min-max scale finite ``values`` to [0, 1]; constant input → 0.5, non-finite → 0."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    out = np.zeros(values.shape, dtype=np.float64)
    if not finite.any():
        return out
    low, high = values[finite].min(), values[finite].max()
    span = high - low
    out[finite] = 0.5 if span == 0 else (values[finite] - low) / span
    return out


def _episode_labels(report: DiagnosticReport, extra: NDArray[np.float64], name: str) -> list[str]:
    return [
        f"episode {e.episode_index} · {e.verdict} · {name} {v:.3g}"
        for e, v in zip(report.episodes, extra, strict=True)
    ]


def log_overview(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    *,
    x_metric: str = "length",
    y_metric: str = "jerk_spike_rate",
) -> None:
    """All episodes as points (``y_metric`` vs ``x_metric``, both min-max scaled), colour = verdict.

    Parameters
    ----------
    report : DiagnosticReport
        Supplies ``per_episode[x_metric]`` and ``per_episode[y_metric]``, shape (n_episodes,).
    """
    x = np.asarray(report.per_episode[x_metric], dtype=np.float64)
    y = np.asarray(report.per_episode[y_metric], dtype=np.float64)
    positions = np.column_stack([normalized_unit(x), 1.0 - normalized_unit(y)])  # y up
    class_ids = VERDICT_CLASS_IDS[np.searchsorted(["FAIL", "PASS", "WARN"], report.verdicts)]
    labels = [
        f"{label} · {x_metric} {a:.4g}"
        for label, a in zip(_episode_labels(report, y, y_metric), x, strict=True)
    ]
    rec.log(
        OVERVIEW,
        rr.Points2D(
            positions, class_ids=class_ids, labels=labels, radii=_POINT_RADIUS, show_labels=False
        ),
        static=True,
    )


def log_embedding(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    pca_2d: NDArray[np.float64],
    pca_3d: NDArray[np.float64] | None,
    class_ids: NDArray[np.uint16],
) -> None:
    """PCA embedding points (static); hovering shows episode id and verdict.

    Parameters
    ----------
    pca_2d : ndarray of shape (n_episodes, 2)
    pca_3d : ndarray of shape (n_episodes, 3) or None
    class_ids : ndarray of shape (n_episodes,), uint16
        Selection class of every episode (:data:`inspector.classes.SELECTION_CLASSES`).
    """
    novelty = np.asarray(
        report.per_episode.get("novelty", np.full(len(report.episodes), np.nan)), np.float64
    )
    labels = _episode_labels(report, novelty, "novelty")
    common = {"class_ids": class_ids, "labels": labels, "radii": _POINT_RADIUS}
    rec.log(EMBEDDING_2D, rr.Points2D(pca_2d, show_labels=False, **common), static=True)
    if pca_3d is not None:
        rec.log(EMBEDDING_3D, rr.Points3D(pca_3d, show_labels=False, **common), static=True)


def log_selection_classes(
    rec: rr.RecordingStream, class_ids: NDArray[np.uint16], *, has_3d: bool
) -> None:
    """Overwrite only the embedding's class ids (what a retention change sends)."""
    rec.log(EMBEDDING_2D, rr.Points2D.from_fields(class_ids=class_ids), static=True)
    if has_3d:
        rec.log(EMBEDDING_3D, rr.Points3D.from_fields(class_ids=class_ids), static=True)


def log_embedding_colors(
    rec: rr.RecordingStream, colors: NDArray[np.uint8] | None, *, has_3d: bool
) -> None:
    """Explicit per-point colours ``(n_episodes, 3)``; None clears them (class colours again)."""
    colors = np.zeros((0, 3), np.uint8) if colors is None else colors
    rec.log(EMBEDDING_2D, rr.Points2D.from_fields(colors=colors), static=True)
    if has_3d:
        rec.log(EMBEDDING_3D, rr.Points3D.from_fields(colors=colors), static=True)


def _flag_steps(result: EpisodeResult, kind: str) -> NDArray[np.int64]:
    """Every step inside ``kind``'s ranges, sorted, no repeats."""
    ranges = [r for f in result.flags if f.kind == kind for r in f.steps]
    if not ranges:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate([np.arange(a, b) for a, b in ranges]))


def _log_series(
    rec: rr.RecordingStream,
    path: str,
    values: NDArray,
    steps: NDArray[np.int64],
    names: tuple[str, ...],
    *,
    points: bool = False,
) -> None:
    colors = _PALETTE[np.arange(len(names)) % len(_PALETTE)]
    style = (
        rr.SeriesPoints(names=list(names), colors=colors, markers=["cross"] * len(names))
        if points
        else rr.SeriesLines(names=list(names), colors=colors)
    )
    rec.log(path, style, static=True)
    rec.send_columns(
        path,
        indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=steps)],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _log_flag_ranges(
    rec: rr.RecordingStream, root: str, result: EpisodeResult, n_steps: int
) -> bool:
    """0/1 indicator per flag kind with step ranges, plus a text event at each range start."""
    ranged = [f for f in result.flags if f.steps]
    if not ranged:
        return False
    kinds = tuple(dict.fromkeys(f.kind for f in ranged))
    inside = np.zeros((n_steps, len(kinds)), dtype=np.float64)
    for column, kind in enumerate(kinds):
        inside[np.clip(_flag_steps(result, kind), 0, n_steps - 1), column] = 1.0
    _log_series(rec, f"{root}/flags", inside, np.arange(n_steps), kinds)
    starts = np.array([r[0] for f in ranged for r in f.steps], dtype=np.int64)
    texts = [f"{f.kind} steps {a}–{b}: {f.message}" for f in ranged for a, b in f.steps]
    levels = ["ERROR" if f.severity == "FAIL" else "WARN" for f in ranged for _ in f.steps]
    rec.send_columns(
        f"{root}/flag_events",
        indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=starts)],
        columns=rr.TextLog.columns(text=texts, level=levels),
    )
    return True


def log_episode(
    rec: rr.RecordingStream, batch: EpisodeBatch, report: DiagnosticReport, position: int
) -> dict[str, str]:
    """Traces of the episode at ``position`` under ``episodes/<episode_index>``.

    Logs the action (one series per dimension, named after the joints), the state, jerk-spike
    markers and the flagged step ranges, each with one ``send_columns`` call on the ``step``
    timeline.

    Returns
    -------
    dict of str to str
        Views this episode cannot fill (keys ``state``, ``flags``), with the reason; pass it
        to :func:`layouts.inspector.inspector_blueprint` as ``notes``.
    """
    result = report.episodes[position]
    root = episode_root(result.episode_index)
    rows = batch.episode_rows(position)
    action = batch.action[rows]
    steps = np.arange(action.shape[0], dtype=np.int64)
    _log_series(rec, f"{root}/action", action, steps, batch.action_names)
    notes: dict[str, str] = {}
    if batch.state is None:
        notes["state"] = "This dataset has no state channel, so there is no state trace."
    else:
        _log_series(rec, f"{root}/state", batch.state[rows], steps, batch.state_names)
    spikes = _flag_steps(result, "jerk_spikes")
    spikes = spikes[spikes < action.shape[0]]
    if spikes.size:
        names = tuple(f"{n} jerk spike" for n in batch.action_names)
        _log_series(rec, f"{root}/action_spikes", action[spikes], spikes, names, points=True)
    if not _log_flag_ranges(rec, root, result, action.shape[0]):
        notes["flags"] = (
            f"Episode {result.episode_index} has no flagged step ranges (verdict {result.verdict})."
        )
    return notes


def _verdict_line(result: EpisodeResult) -> str:
    reasons = "; ".join(f"{f.kind}: {f.message}" for f in result.flags)
    return f"episode {result.episode_index} {result.verdict}" + (f" — {reasons}" if reasons else "")


def log_verdict_log(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    *,
    positions: NDArray[np.int64] | None = None,
) -> None:
    """Verdict and advice of flagged episodes (or of ``positions``) as text rows at step 0."""
    if positions is None:
        positions = np.flatnonzero(report.verdicts != "PASS")
        counts = report.verdict_counts()
        summary = f"{len(report.episodes)} episodes: " + ", ".join(
            f"{k} {v}" for k, v in counts.items()
        )
        texts, levels = [summary], ["INFO"]
    else:
        texts, levels = [], []
    texts += [_verdict_line(report.episodes[int(p)]) for p in positions]
    levels += [_LEVEL[report.episodes[int(p)].verdict] for p in positions]
    if not texts:
        return
    rec.send_columns(
        LOG,
        indexes=[rr.TimeColumn(STEP_TIMELINE, sequence=np.zeros(len(texts), dtype=np.int64))],
        columns=rr.TextLog.columns(text=texts, level=levels),
    )


def append_episode(
    rec: rr.RecordingStream, batch: EpisodeBatch, report: DiagnosticReport, position: int
) -> dict[str, str]:
    """Live mode: log one more episode's traces and its verdict line (overview/embedding are
    re-logged by the caller, which is one call each)."""
    notes = log_episode(rec, batch, report, position)
    log_verdict_log(rec, report, positions=np.array([position], dtype=np.int64))
    return notes
