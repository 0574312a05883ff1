"""Self-contained offline HTML report: one file, inline CSS and SVG, no scripts, no requests."""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape
from typing import TYPE_CHECKING

import numpy as np

from calibra_engine.reports import DiagnosticReport, worst_episodes

if TYPE_CHECKING:
    from calibra_engine.predict.api import Prediction

__all__ = ["histogram_svg", "render_html"]

_AXES = ("temporal", "smoothness", "coverage", "task", "faults")
_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
h1{font-size:1.5em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0}td,th{padding:3px 8px;border-bottom:1px solid #eee;
text-align:left;vertical-align:top}td.n{text-align:right;font-variant-numeric:tabular-nums}
.PASS{color:#17803d}.WARN{color:#b26b00}.FAIL{color:#c0262d;font-weight:bold}
.charts{display:flex;flex-wrap:wrap;gap:12px}figure{margin:0}figcaption{font-size:12px;color:#555}
"""


def _fmt(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.4g}"


def histogram_svg(
    values: Sequence[float] | np.ndarray, *, n_bins: int = 20, width: int = 240, height: int = 90
) -> str:
    """An inline SVG histogram of the finite ``values`` (an empty frame when there are none)."""
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    parts = [
        f'<svg width="{width}" height="{height}" viewBox="0 0 {width} {height}" role="img">',
        f'<rect x="0" y="0" width="{width}" height="{height}" fill="#fafafa" stroke="#ddd"/>',
    ]
    if finite.size:
        low, high = float(finite.min()), float(finite.max())
        if high <= low:
            high = low + 1.0
        counts, _ = np.histogram(finite, bins=n_bins, range=(low, high))
        bar_w = (width - 4) / n_bins
        top = counts.max()
        for i, count in enumerate(counts.tolist()):
            h = (height - 16) * count / top
            x = 2 + i * bar_w
            parts.append(
                f'<rect x="{x:.1f}" y="{height - 14 - h:.1f}" width="{bar_w - 1:.1f}" '
                f'height="{h:.1f}" fill="#4a78c2"><title>{count}</title></rect>'
            )
        parts.append(
            f'<text x="2" y="{height - 2}" font-size="10">{escape(_fmt(low))}</text>'
            f'<text x="{width - 2}" y="{height - 2}" font-size="10" text-anchor="end">'
            f"{escape(_fmt(high))}</text>"
        )
    parts.append("</svg>")
    return "".join(parts)


def _summary(report: DiagnosticReport) -> list[str]:
    d = report.dataset
    counts = report.verdict_counts()
    rows = [
        ("path", d.get("path")),
        ("format", f"{d.get('format')} {d.get('version') or ''}"),
        ("episodes", d.get("episodes")),
        ("steps", d.get("steps")),
        ("fps_hz", d.get("fps_hz")),
        ("timestamps synthesized", d.get("timestamps_synthesized")),
    ]
    out = ["<h2>Summary</h2><table>"]
    out += [f"<tr><th>{escape(k)}</th><td>{escape(str(v))}</td></tr>" for k, v in rows]
    verdicts = " ".join(f'<span class="{v}">{v} {n}</span>' for v, n in counts.items())
    out.append(f"<tr><th>verdicts</th><td>{verdicts}</td></tr></table>")
    out += [f"<p>warning: {escape(w)}</p>" for w in d.get("warnings", [])]
    return out


def _metric_table(report: DiagnosticReport) -> list[str]:
    out = [
        "<h2>Metrics</h2><p>Mean over episodes with a 95% bootstrap CI over episodes.</p>",
        "<table><tr><th>axis</th><th>metric</th><th>value</th><th>95% CI</th><th>unit</th></tr>",
    ]
    for name, m in sorted(report.metrics.items(), key=lambda kv: (kv[1].axis, kv[0])):
        out.append(
            f"<tr><td>{escape(m.axis)}</td><td>{escape(name)}</td><td class=n>{_fmt(m.value)}"
            f"</td><td class=n>[{_fmt(m.ci95[0])}, {_fmt(m.ci95[1])}]</td>"
            f"<td>{escape(m.unit)}</td></tr>"
        )
    out.append("</table>")
    return out


def _axis_charts(report: DiagnosticReport) -> list[str]:
    out = ["<h2>Per-axis distributions</h2><p>Histograms of per-episode values.</p>"]
    for axis in _AXES:
        names = sorted(n for n, m in report.metrics.items() if m.axis == axis)
        names = [n for n in names if n in report.per_episode]
        if not names:
            continue
        out.append(f'<h3>{escape(axis)}</h3><div class="charts">')
        for name in names:
            out.append(
                f"<figure>{histogram_svg(report.per_episode[name])}"
                f"<figcaption>{escape(name)}</figcaption></figure>"
            )
        out.append("</div>")
    return out


def _worst(report: DiagnosticReport, n_worst: int) -> list[str]:
    worst = worst_episodes(report, n_worst)
    out = [f"<h2>Worst episodes ({len(worst)})</h2>"]
    if not worst:
        return [*out, "<p>No flagged episodes.</p>"]
    out.append("<table><tr><th>episode</th><th>verdict</th><th>reasons</th></tr>")
    for e in worst:
        reasons = "<br>".join(
            f"{escape(f.kind)} [{escape(f.claim)}]: {escape(f.message)}" for f in e.flags
        )
        out.append(
            f'<tr><td class=n>{e.episode_index}</td><td class="{e.verdict}">{e.verdict}</td>'
            f"<td>{reasons}</td></tr>"
        )
    out.append("</table>")
    return out


def _predictions(predictions: Sequence[Prediction]) -> list[str]:
    if not predictions:
        return []
    out = [
        "<h2>Predicted training success per policy</h2>",
        "<table><tr><th>policy</th><th>score</th><th>heuristic</th><th>weights</th>"
        "<th>deductions (claim, confidence)</th></tr>",
    ]
    for p in predictions:
        lines = "<br>".join(
            f"-{d.points:.1f} {escape(d.claim_id)} ({escape(d.confidence)}): {escape(d.reason())}"
            for d in p.deductions
        )
        out.append(
            f"<tr><td>{escape(str(p.policy))}</td><td class=n>{p.score:.1f}</td>"
            f"<td class=n>{p.heuristic_score:.1f}</td><td>{escape(p.weights_source)}</td>"
            f"<td>{lines or 'none'}</td></tr>"
        )
    out.append("</table>")
    return out


def render_html(
    report: DiagnosticReport,
    *,
    predictions: Sequence[Prediction] = (),
    n_worst: int = 10,
) -> str:
    """The whole report as one self-contained HTML document.

    Parameters
    ----------
    report : DiagnosticReport
        With dataset-level metrics.
    predictions : sequence of Prediction, default=()
        Predicted scores to list (one per policy).
    n_worst : int, default=10

    Returns
    -------
    str
        HTML with inline CSS and SVG only: no scripts, no external URLs.
    """
    title = f"calibra report: {report.dataset.get('path', '')}"
    body = [
        f"<h1>{escape(title)}</h1>",
        f"<p>calibra {escape(report.calibra_version)}, bootstrap seed {report.seed}</p>",
        *_summary(report),
        *_metric_table(report),
        *_axis_charts(report),
        *_worst(report, n_worst),
        *_predictions(predictions),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
