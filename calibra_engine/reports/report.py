"""DiagnosticReport: the audit result as data, serialised to versioned JSON, Markdown and CSV."""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SCHEMA_VERSION",
    "DiagnosticReport",
    "DuplicateGroup",
    "EpisodeResult",
    "Flag",
    "MetricSummary",
    "worst_episodes",
]

SCHEMA_VERSION = "1.0"
VERDICT_RANK = {"PASS": 0, "WARN": 1, "FAIL": 2}


def _number(value: float | None) -> float | None:
    """JSON-safe float: NaN/inf become null."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class Flag:
    """One finding in one episode, citing the claim (threshold) it comes from.

    ``steps`` is ``(start_step, stop_step)`` within the episode (stop exclusive), or None
    when the finding concerns the whole episode. ``threshold`` is the limit that fired:
    ``fail_threshold`` on a flag escalated to FAIL, else ``warn_threshold`` (None on a
    definitional check). ``duplicate_of`` is the kept member of a duplicate group (episode
    index) on ``exact_duplicate`` / ``near_duplicate`` flags, else None.
    """

    kind: str
    episode_index: int
    severity: str
    value: float
    threshold: float | None
    claim: str
    message: str
    steps: tuple[tuple[int, int], ...] = ()
    confidence: str = ""
    warn_threshold: float | None = None
    fail_threshold: float | None = None
    duplicate_of: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``frames`` holds the step ranges, LeRobot's word for steps)."""
        out = {
            "kind": self.kind,
            "severity": self.severity,
            "frames": [list(r) for r in self.steps],
            "value": _number(self.value),
            "threshold": _number(self.threshold),
            "warn_threshold": _number(self.warn_threshold),
            "fail_threshold": _number(self.fail_threshold),
            "claim": self.claim,
            "confidence": self.confidence,
            "message": self.message,
        }
        if self.duplicate_of is not None:
            out["duplicate_of"] = int(self.duplicate_of)
        return out


@dataclass(frozen=True)
class DuplicateGroup:
    """Episodes that copy each other (a connected component of the duplicate relation).

    Attributes
    ----------
    kept : int
        Episode index of the member kept (fewest and least severe other flags; ties: the
        lowest episode position); every other member carries a duplicate flag naming it.
    members : tuple of int
        Episode indices of every member, the kept one included, in episode-position order.
    distance : float
        Largest RMS fingerprint distance of the links that join the group (0 when every
        member is a bit-identical copy), in dataset range-scale units.
    """

    kept: int
    members: tuple[int, ...]
    distance: float

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "kept": self.kept,
            "members": list(self.members),
            "distance": _number(self.distance),
        }


@dataclass(frozen=True)
class MetricSummary:
    """A dataset-level value: mean over episodes with a 95% bootstrap CI over episodes."""

    name: str
    value: float
    ci95: tuple[float, float]
    unit: str
    axis: str
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "value": _number(self.value),
            "ci95": [_number(self.ci95[0]), _number(self.ci95[1])],
            "unit": self.unit,
            "axis": self.axis,
            "description": self.description,
        }


@dataclass(frozen=True)
class EpisodeResult:
    """Verdict of one episode with its flags."""

    episode_index: int
    length: int
    verdict: str
    flags: tuple[Flag, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "episode_index": self.episode_index,
            "length": self.length,
            "verdict": self.verdict,
            "flags": [f.to_dict() for f in self.flags],
        }


@dataclass(frozen=True, eq=False)
class DiagnosticReport:
    """Everything ``calibra audit`` found.

    Attributes
    ----------
    dataset : mapping
        format, path, version, episodes, steps, fps_hz, action/state dims and names,
        timestamps_synthesized, warnings.
    metrics : mapping of str to MetricSummary
    episodes : sequence of EpisodeResult, in episode-position order
    per_episode : mapping of str to ndarray of shape (n_episodes,)
        Every per-episode metric value (the inspector and coreset read these).
    seed : int
        Seed of the bootstrap resampling.
    duplicate_groups : sequence of DuplicateGroup
        Exact and near-duplicate groups, in the position order of their first member.
    """

    dataset: Mapping[str, Any]
    metrics: Mapping[str, MetricSummary]
    episodes: Sequence[EpisodeResult]
    per_episode: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)
    seed: int = 0
    claims_used: Sequence[str] = ()
    calibra_version: str = ""
    duplicate_groups: Sequence[DuplicateGroup] = ()

    @property
    def verdicts(self) -> NDArray[np.str_]:
        """Verdict per episode position."""
        return np.array([e.verdict for e in self.episodes])

    def verdict_counts(self) -> dict[str, int]:
        """Number of PASS / WARN / FAIL episodes."""
        counts = Counter(e.verdict for e in self.episodes)
        return {v: counts.get(v, 0) for v in ("PASS", "WARN", "FAIL")}

    def flag_counts(self) -> dict[str, int]:
        """Number of episodes carrying each flag kind, most common first (ties: first seen)."""
        # dict.fromkeys, not a set: a set's order follows the per-process string hash seed
        flagged = (e.flags for e in self.episodes if e.flags)
        counts = Counter(k for flags in flagged for k in dict.fromkeys(f.kind for f in flags))
        return dict(counts.most_common())

    def to_dict(self) -> dict[str, Any]:
        """The versioned JSON document (schema in docs/report-schema.md)."""
        return {**self._head(), "episodes": [e.to_dict() for e in self.episodes]}

    def _head(self) -> dict[str, Any]:
        """:meth:`to_dict` without its last key, ``episodes``."""
        return {
            "schema_version": SCHEMA_VERSION,
            "calibra_version": self.calibra_version,
            "seed": self.seed,
            "dataset": dict(self.dataset),
            "summary": {"verdicts": self.verdict_counts(), "flags": self.flag_counts()},
            "metrics": {name: m.to_dict() for name, m in self.metrics.items()},
            "claims_used": list(self.claims_used),
            "duplicate_groups": [g.to_dict() for g in self.duplicate_groups],
        }

    def to_json(self, *, indent: int | None = 2) -> str:
        """JSON text of :meth:`to_dict`: indented, each episode on one line.

        The head (dataset, summary, metrics, groups) is indented by ``indent``; each entry of
        ``episodes`` is one compact line (``", "``, ``": "`` separators), so the C encoder
        writes them (``json`` falls back to pure Python whenever it indents: 1 s for 100,000
        episodes) and a diff of two reports shows one line per changed episode.
        ``indent=None``: everything on one line.
        """
        if indent is None:
            return json.dumps(self.to_dict(), allow_nan=False)
        head = json.dumps(self._head(), indent=indent, allow_nan=False)
        pad = " " * indent
        if not self.episodes:
            return f'{head[:-2]},\n{pad}"episodes": []\n}}'
        encode = json.JSONEncoder(allow_nan=False).encode
        verdicts = {v: encode(v) for v in {e.verdict for e in self.episodes}}
        rows = f",\n{pad}{pad}".join(
            encode(e.to_dict())
            if e.flags
            # the same bytes as encode(e.to_dict()) for an episode without flags
            else (
                f'{{"episode_index": {int(e.episode_index)}, "length": {int(e.length)}, '
                f'"verdict": {verdicts[e.verdict]}, "flags": []}}'
            )
            for e in self.episodes
        )
        return f'{head[:-2]},\n{pad}"episodes": [\n{pad}{pad}{rows}\n{pad}]\n}}'

    def episodes_csv(self) -> str:
        """One row per episode: index, length, verdict, flag kinds, then every per-episode metric."""
        names = sorted(self.per_episode)
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["episode_index", "length", "verdict", "flags", *names])
        for position, episode in enumerate(self.episodes):
            values = [_number(self.per_episode[n][position]) for n in names]
            kinds = ";".join(sorted({f.kind for f in episode.flags}))
            writer.writerow(
                [episode.episode_index, episode.length, episode.verdict, kinds]
                + ["" if v is None else f"{v:.6g}" for v in values]
            )
        return out.getvalue()

    def to_markdown(self, *, n_worst: int = 10) -> str:
        """A Markdown summary: dataset facts, metrics with CIs, worst episodes with reasons."""
        d = self.dataset
        counts = self.verdict_counts()
        lines = [
            f"# calibra audit: {d.get('path', '')}",
            "",
            f"- format: {d.get('format')} {d.get('version') or ''}".rstrip(),
            f"- episodes: {d.get('episodes')}, steps: {d.get('steps')}, fps: {d.get('fps_hz')}",
            f"- verdicts: PASS {counts['PASS']}, WARN {counts['WARN']}, FAIL {counts['FAIL']}",
        ]
        lines += [f"- warning: {w}" for w in d.get("warnings", [])]
        lines += [
            f"- duplicate group: keep {g.kept}, drop "
            + ", ".join(str(m) for m in g.members if m != g.kept)
            + f" (distance {g.distance:.3f})"
            for g in self.duplicate_groups
        ]
        lines += ["", "| axis | metric | value | 95% CI | unit |", "|---|---|---|---|---|"]
        for name, m in self.metrics.items():
            lines.append(
                f"| {m.axis} | {name} | {_fmt(m.value)} | "
                f"[{_fmt(m.ci95[0])}, {_fmt(m.ci95[1])}] | {m.unit} |"
            )
        worst = worst_episodes(self, n_worst)
        if worst:
            lines += [
                "",
                "## Worst episodes",
                "",
                "| episode | verdict | reasons |",
                "|---|---|---|",
            ]
            for e in worst:
                reasons = "; ".join(
                    f"{f.kind}: {f.message} ({f.claim}, {f.confidence or 'n/a'})" for f in e.flags
                )
                lines.append(f"| {e.episode_index} | {e.verdict} | {reasons} |")
        return "\n".join(lines) + "\n"


def _fmt(value: float) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.4g}"


def worst_episodes(report: DiagnosticReport, n: int) -> list[EpisodeResult]:
    """Flagged episodes, FAIL before WARN, most flags first."""
    flagged = [e for e in report.episodes if e.verdict != "PASS"]
    flagged.sort(key=lambda e: (-VERDICT_RANK[e.verdict], -len(e.flags), e.episode_index))
    return flagged[:n]
