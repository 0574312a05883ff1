"""Terminal rendering of reports with rich (tables, colours when stdout is a terminal)."""

from __future__ import annotations

import math

from calibra_engine.reports import DiagnosticReport, worst_episodes

__all__ = ["duplicate_line", "print_audit"]

_VERDICT_STYLE = {"PASS": "green", "WARN": "yellow", "FAIL": "bold red"}


def _fmt(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.4g}"


def _metrics_table(report: DiagnosticReport) -> object:
    """Metrics grouped under one heading row per axis; metric names are never cut.

    Without an axis column the table fits 80 columns (the longest name,
    ``velocity_discontinuity_rate``, plus value, CI and unit take 76); the CI wraps at
    its comma on narrower terminals.
    """
    from itertools import groupby

    from rich.table import Table

    table = Table(title="dataset metrics (mean over episodes, 95% bootstrap CI over episodes)")
    table.add_column("axis / metric", no_wrap=True)
    table.add_column("value", justify="right", no_wrap=True)
    table.add_column("95% CI", justify="right")
    table.add_column("unit")
    ordered = sorted(report.metrics.items(), key=lambda kv: (kv[1].axis, kv[0]))
    for axis, group in groupby(ordered, key=lambda kv: kv[1].axis):
        table.add_row(f"[bold]{axis}[/bold]", "", "", "")
        for name, m in group:
            ci = f"[{_fmt(m.ci95[0])}, {_fmt(m.ci95[1])}]"
            table.add_row(f"  {name}", _fmt(m.value), ci, m.unit)
    return table


def duplicate_line(report: DiagnosticReport, *, n_groups: int = 5) -> str:
    """One line naming the duplicate groups: the member kept and the copies to drop."""
    groups = report.duplicate_groups
    parts = []
    for group in groups[:n_groups]:
        dropped = ", ".join(str(m) for m in group.members if m != group.kept)
        parts.append(f"keep {group.kept}, drop {dropped} (distance {group.distance:.3f})")
    more = f"; {len(groups) - n_groups} more" if len(groups) > n_groups else ""
    noun = "group" if len(groups) == 1 else "groups"
    return f"duplicates: {len(groups)} {noun} — " + "; ".join(parts) + more


def print_audit(report: DiagnosticReport, *, n_worst: int = 10) -> None:
    """Print the audit summary: dataset facts, metrics per axis with CIs, worst episodes."""
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False)
    d = report.dataset
    console.print(
        f"[bold]{d['path']}[/bold]  {d['format']} {d.get('version') or ''}  "
        f"{d['episodes']} episodes, {d['steps']} steps, "
        f"fps {_fmt(d.get('fps_hz'))}{' (synthesized timestamps)' if d.get('timestamps_synthesized') else ''}"
    )
    for warning in d.get("warnings", []):
        console.print(f"[yellow]warning:[/yellow] {warning}")
    console.print(_metrics_table(report))
    counts = report.verdict_counts()
    console.print(
        "verdicts: " + "  ".join(f"[{_VERDICT_STYLE[v]}]{v} {n}[/]" for v, n in counts.items())
    )
    flags = report.flag_counts()
    if flags:
        console.print("flags: " + ", ".join(f"{k} ×{n}" for k, n in flags.items()))
    if report.duplicate_groups:
        console.print(duplicate_line(report))
    worst = worst_episodes(report, n_worst)
    if worst:
        table = Table(title=f"worst {len(worst)} episodes")
        table.add_column("episode", justify="right")
        table.add_column("verdict")
        table.add_column("reasons")
        for e in worst:
            reasons = "\n".join(
                f"{f.kind}: {f.message} [dim]({f.claim}, {f.confidence or 'n/a'})[/dim]"
                for f in e.flags
            )
            table.add_row(
                str(e.episode_index), f"[{_VERDICT_STYLE[e.verdict]}]{e.verdict}[/]", reasons
            )
        console.print(table)
