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
    FILTERED,
    NOT_SELECTED,
    SELECTED,
    SELECTION_CLASSES,
    VERDICT_CLASS_IDS,
    VERDICT_CLASSES,
)
from inspector.legend import (
    NO_VALUE_RGB,
    LegendEntry,
    legend_positions,
    selection_legend,
    unplaced_episodes,
    verdict_legend,
)
from inspector.traces import log_episode
from layouts.inspector import (
    EMBEDDING_2D,
    EMBEDDING_3D,
    EMBEDDING_LEGEND,
    EMBEDDING_PICK_2D,
    EMBEDDING_PICK_3D,
    LOG,
    OVERVIEW,
    OVERVIEW_LEGEND,
    OVERVIEW_PICK,
    UNPLACED_NOTE,
)

__all__ = [
    "append_episode",
    "log_annotations",
    "log_embedding",
    "log_embedding_colors",
    "log_embedding_legend",
    "log_episode",
    "log_legend",
    "log_notes",
    "log_overview",
    "log_pick",
    "log_selection_classes",
    "log_verdict_log",
    "normalized_unit",
    "overview_positions",
]

STEP_TIMELINE = "step"
_LEVEL = {"PASS": "INFO", "WARN": "WARN", "FAIL": "ERROR"}
_POINT_RADIUS = rr.Radius.ui_points(5.0)
# the shown episode: a black disc under a white one under its own point, a ring that reads
# on light and dark themes whatever the point's colour
_PICK_RADII = rr.Radius.ui_points([11.0, 8.0])
_PICK_RGB = np.array([[0, 0, 0], [255, 255, 255]], dtype=np.uint8)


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
    positions = overview_positions(report, x_metric=x_metric, y_metric=y_metric)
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
    entries = verdict_legend(report.verdicts)
    n_missing = int((~np.isfinite(positions).all(axis=1)).sum())
    if n_missing:
        entries.append((f"no {y_metric} value ({n_missing}, not drawn)", NO_VALUE_RGB))
    log_legend(
        rec, OVERVIEW_LEGEND, entries, legend_positions(np.array([[0, 0], [1, 1.0]]), len(entries))
    )


def overview_positions(
    report: DiagnosticReport, *, x_metric: str = "length", y_metric: str = "jerk_spike_rate"
) -> NDArray[np.float64]:
    """Overview coordinates (n_episodes, 2) in [0, 1]², y up; NaN where a metric is not finite.

    An episode without a value is not drawn (never placed at a corner as if its value were
    the minimum); the overview's legend counts such episodes.
    """
    x = np.asarray(report.per_episode[x_metric], dtype=np.float64)
    y = np.asarray(report.per_episode[y_metric], dtype=np.float64)
    positions = np.column_stack([normalized_unit(x), 1.0 - normalized_unit(y)])
    positions[~(np.isfinite(x) & np.isfinite(y))] = np.nan
    return positions


def log_legend(
    rec: rr.RecordingStream, entity: str, entries: list[LegendEntry], positions: NDArray
) -> None:
    """A legend drawn inside a 2-D view: one labelled swatch per entry at ``positions`` (n, 2).

    An entry whose colour is None is a title: its label without a swatch.
    """
    colors = np.array([rgb or (90, 90, 90) for _, rgb in entries], dtype=np.uint8)
    radii = [0.0 if rgb is None else 5.0 for _, rgb in entries]
    rec.log(
        entity,
        rr.Points2D(
            positions,
            colors=colors.reshape(-1, 3),
            labels=[label for label, _ in entries],
            radii=rr.Radius.ui_points(radii),
            show_labels=True,
        ),
        static=True,
    )


def log_pick(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    position: int,
    pca_2d: NDArray[np.float64] | None,
    pca_3d: NDArray[np.float64] | None,
) -> None:
    """Ring the shown episode in the overview and in the 2-D / 3-D embedding.

    A black and a white disc drawn under the episode's own point (its colour stays visible
    inside the ring), labelled ``episode <i> (shown)``. An episode without a finite position
    clears the marker.
    """
    label = [f"episode {report.episodes[position].episode_index} (shown)"]
    targets = [(OVERVIEW_PICK, overview_positions(report))]
    targets += [(EMBEDDING_PICK_2D, pca_2d), (EMBEDDING_PICK_3D, pca_3d)]
    for entity, points in targets:
        if points is None:
            continue
        where = np.asarray(points, dtype=np.float64)[[position, position]]
        if not np.isfinite(where).all():
            rec.log(entity, rr.Clear(recursive=False), static=True)
            continue
        archetype = rr.Points3D if where.shape[1] == 3 else rr.Points2D
        extra = {} if where.shape[1] == 3 else {"draw_order": 29.0}
        rec.log(
            entity,
            archetype(
                where, colors=_PICK_RGB, radii=_PICK_RADII, labels=["", *label], show_labels=True,
                **extra,
            ),
            static=True,
        )  # fmt: skip


def log_embedding(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    pca_2d: NDArray[np.float64],
    pca_3d: NDArray[np.float64] | None,
    class_ids: NDArray[np.uint16],
) -> dict[str, str]:
    """PCA embedding points (static), their legend, and the note on episodes without a place.

    Every episode keeps its row (class ids and colours are per episode); a row that is not
    finite is not drawn and is listed in ``notes/unplaced`` with its verdict and flags.

    Parameters
    ----------
    pca_2d : ndarray of shape (n_episodes, 2)
    pca_3d : ndarray of shape (n_episodes, 3) or None
    class_ids : ndarray of shape (n_episodes,), uint16
        Selection class of every episode (:data:`inspector.classes.SELECTION_CLASSES`), or
        verdict class ids (live mode).

    Returns
    -------
    dict of str to str
        ``{"unplaced": text}`` when some episode has no finite position, else empty.
    """
    novelty = np.asarray(
        report.per_episode.get("novelty", np.full(len(report.episodes), np.nan)), np.float64
    )
    labels = _episode_labels(report, novelty, "novelty")
    common = {"class_ids": class_ids, "labels": labels, "radii": _POINT_RADIUS}
    rec.log(EMBEDDING_2D, rr.Points2D(pca_2d, show_labels=False, **common), static=True)
    if pca_3d is not None:
        rec.log(EMBEDDING_3D, rr.Points3D(pca_3d, show_labels=False, **common), static=True)
    if class_ids.size and int(class_ids.max()) >= int(VERDICT_CLASS_IDS.min()):
        entries = verdict_legend(report.verdicts)
    else:
        counts = np.bincount(class_ids, minlength=3)
        keys = {"selected": SELECTED, "not_selected": NOT_SELECTED, "filtered": FILTERED}
        entries = selection_legend({k: int(counts[v]) for k, v in keys.items()})
    return log_embedding_legend(rec, report, entries, pca_2d)


def log_embedding_legend(
    rec: rr.RecordingStream,
    report: DiagnosticReport,
    entries: list[LegendEntry],
    pca_2d: NDArray[np.float64],
) -> dict[str, str]:
    """The 2-D embedding's legend for the active colouring, plus the unplaced-episodes note.

    Returns
    -------
    dict of str to str
        ``{"unplaced": text}`` when some episode has no finite position, else empty.
    """
    # facts of the unplaced episodes only: a retention change re-logs this legend, and
    # walking every episode's flags cost ~100 ms a slider move at 50,000 episodes
    unplaced = np.flatnonzero(~np.isfinite(np.asarray(pca_2d, dtype=np.float64)).all(axis=1))
    episodes = {int(p): report.episodes[int(p)] for p in unplaced}
    positions, text = unplaced_episodes(
        {p: e.episode_index for p, e in episodes.items()},
        {p: e.verdict for p, e in episodes.items()},
        {p: [f.kind for f in e.flags] for p, e in episodes.items()},
        pca_2d,
    )
    entries = list(entries)
    if positions.size:
        entries.append((f"no features ({positions.size}, not drawn: see list)", NO_VALUE_RGB))
        rec.log(
            f"notes/{UNPLACED_NOTE}", rr.TextDocument(text, media_type="text/markdown"), static=True
        )
    log_legend(rec, EMBEDDING_LEGEND, entries, legend_positions(pca_2d, len(entries)))
    return {UNPLACED_NOTE: text} if positions.size else {}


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
