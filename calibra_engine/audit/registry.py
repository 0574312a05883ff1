"""The metric registry: one spec per per-episode metric, as data.

Everything that used to repeat a metric's facts reads them here: the flag kind of a claim's
metric (:data:`FLAG_KIND`, :mod:`calibra_engine.audit.verdicts`), the kinds that poison
training (:data:`POISON_KINDS`, the coreset quality filter), the dataset-level means with
their unit, axis and description (:data:`DATASET_METRICS`), the fault kinds each flag detects
(:func:`detecting_flags`, :mod:`calibra_engine.faultinject`) and the table in
``docs/metric-registry.md`` (:func:`registry_table`; a test keeps it current).

A new metric is a kernel (``calibra_engine/metrics/``), a :class:`MetricSpec` here (plus its
line in ``episode_metrics``) and, when it should raise a flag, a claim in ``claims/``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "BENIGN_KINDS",
    "DATASET_METRICS",
    "FLAG_KIND",
    "METRICS",
    "POISON_KINDS",
    "MetricSpec",
    "detecting_flags",
    "registry_table",
    "spec",
]


@dataclass(frozen=True)
class MetricSpec:
    """Facts about one per-episode metric.

    Attributes
    ----------
    name : str
        Key of the per-episode value (``report.per_episode[name]``, shape (n_episodes,)).
    kernel : str
        Function that measures it, relative to ``calibra_engine`` (docs only).
    unit, axis, description : str
        Unit (``rate`` fraction, ``steps``, ``s``, ``Hz``, ``ratio``, ``""``), axis
        (temporal, smoothness, coverage, task, faults) and one-line definition; those of the
        dataset-level mean when ``summary`` is set.
    summary : str or None
        Name of the dataset-level mean with a bootstrap CI (None: not summarized).
    flag_kind : str or None
        Kind of the flag a claim or check on this metric raises (None: never flagged).
    poisons_training : bool
        A WARN flag of this kind makes the coreset quality filter reject the episode (a FAIL
        always does); meaningful only with a ``flag_kind``.
    claim : str or None
        Id of the claim or definitional check that thresholds it (``claims/``).
    parameters : tuple of str
        Detector parameters the kernel reads from that claim.
    detects : tuple of str
        Fault kinds of :mod:`calibra_engine.faultinject` that this flag detects.
    """

    name: str
    kernel: str
    unit: str
    axis: str
    description: str
    summary: str | None = None
    flag_kind: str | None = None
    poisons_training: bool = False
    claim: str | None = None
    parameters: tuple[str, ...] = ()
    detects: tuple[str, ...] = ()


def _m(name: str, kernel: str, unit: str, axis: str, description: str, **facts) -> MetricSpec:
    return MetricSpec(name, kernel, unit, axis, description, **facts)


_T, _S, _C, _K, _F = "temporal", "smoothness", "coverage", "task", "faults"
_TEMPORAL = "metrics.temporal.temporal_metrics"
_TASK_IDLE = "metrics.task.idle_segments"
_DUPLICATES = "audit.duplicates.group_duplicates"
_SCORING = "audit.scoring.score_episodes"

METRICS: tuple[MetricSpec, ...] = (
    _m("jitter_cv", _TEMPORAL, "ratio", _T, "std(dt)/mean(dt) of regular intervals",
       summary="jitter_cv", flag_kind="timestamp_jitter", poisons_training=True,
       claim="temporal.jitter_cv", detects=("timestamp_jitter",)),
    _m("dropout_rate", _TEMPORAL, "rate", _T, "intervals longer than 2x nominal",
       summary="dropout_rate"),
    _m("n_missing_steps", _TEMPORAL, "steps", _T, "steps lost in gaps, per episode",
       summary="n_missing_steps", flag_kind="dropped_frames", poisons_training=True,
       claim="temporal.n_missing_steps", parameters=("dropout_factor",),
       detects=("dropped_frames",)),
    _m("n_non_monotonic", _TEMPORAL, "steps", _T, "intervals where the clock goes backwards",
       flag_kind="non_monotonic_timestamps", poisons_training=True,
       claim="check.non_monotonic_timestamps"),
    _m("ldlj", "metrics.smoothness.ldlj_windowed", "", _S,
       "log dimensionless jerk, median over 2 s windows", summary="ldlj"),
    _m("jerk_spike_rate", "metrics.smoothness.jerk_spikes", "rate", _S,
       "jerk-spike events per step", summary="jerk_spike_rate", flag_kind="jerk_spikes",
       poisons_training=True, claim="smoothness.jerk_spike_rate",
       parameters=("spike_magnitude", "impulse_own_steps"),
       detects=("jerk_spikes", "small_jerk_spikes")),
    _m("n_jerk_spikes", "metrics.smoothness.jerk_spikes", "steps", _S,
       "jerk-spike events in the episode"),
    _m("velocity_discontinuity_rate", "metrics.smoothness.velocity_discontinuities", "rate",
       _S, "steps with a velocity jump beyond the pooled threshold",
       summary="velocity_discontinuity_rate", flag_kind="velocity_discontinuity",
       claim="smoothness.velocity_discontinuity_rate", parameters=("jump_speed",)),
    _m("novelty", "audit.duplicates.novelty", "ratio", _C,
       "nearest-episode distance / median distance", summary="novelty"),
    _m("length", "batch.EpisodeBatch.lengths", "steps", _K, "steps per episode",
       summary="length"),
    _m("duration_s", "batch.EpisodeBatch.lengths", "s", _K, "episode duration",
       summary="duration_s"),
    _m("contact_density", "metrics.task.gripper_events", "rate", _K,
       "steps with the gripper closed", summary="contact_density"),
    _m("grasp_event_rate", "metrics.task.gripper_events", "Hz", _K,
       "open-to-closed transitions per s", summary="grasp_event_rate"),
    _m("idle_start_s", _TASK_IDLE, "s", _K, "idle time before the first motion"),
    _m("idle_end_s", _TASK_IDLE, "s", _K, "idle time after the last motion"),
    _m("idle_rate", _TASK_IDLE, "rate", _K, "idle steps at the start or end / length",
       summary="idle_rate", flag_kind="idle", claim="task.idle_rate",
       parameters=("idle_speed_steps",)),
    _m("truncated", "metrics.task.truncated", "rate", _K,
       "short episodes ending far from the usual end", summary="truncated_rate",
       flag_kind="truncated", poisons_training=True, claim="task.truncated",
       detects=("truncation",)),
    _m("short_episode", "metrics.task.episode_length_flags", "rate", _K,
       "episodes below Q1 - 1.5 IQR", summary="short_episode_rate", flag_kind="short_episode",
       poisons_training=True, claim="task.short_episode", detects=("truncation",)),
    _m("final_distance", "metrics.task.truncated", "ratio", _K,
       "distance of the final state to the usual one"),
    _m("frozen_rate", "metrics.faults.frozen_blocks", "rate", _F,
       "steps inside frozen action blocks", summary="frozen_rate", flag_kind="frozen_block",
       poisons_training=True, claim="faults.frozen_rate",
       parameters=("min_steps", "min_fraction"), detects=("frozen_block",)),
    _m("zeroed_rate", "metrics.faults.zeroed_blocks", "rate", _F,
       "steps inside all-zero action blocks", summary="zeroed_rate", flag_kind="zeroed_block",
       poisons_training=True, claim="faults.zeroed_rate", parameters=("min_steps",),
       detects=("zeroed_block",)),
    _m("n_non_finite_steps", "metrics.faults.non_finite", "steps", _F,
       "steps holding NaN or inf", flag_kind="non_finite", poisons_training=True,
       claim="check.non_finite", detects=("nan_values",)),
    _m("n_dead_dims", "metrics.faults.dead_dimensions", "dims", _F,
       "action dimensions constant here that move in the other episodes",
       flag_kind="dead_dimension", poisons_training=True, claim="faults.n_dead_dims",
       parameters=("moving_rate_min", "min_episodes"), detects=("dead_dimension",)),
    _m("is_exact_duplicate", _DUPLICATES, "0/1", _F,
       "bit-identical copy of its group's kept episode", flag_kind="exact_duplicate",
       poisons_training=True, claim="check.exact_duplicate", detects=("exact_duplicate",)),
    _m("near_duplicate_distance", _DUPLICATES, "ratio", _F,
       "RMS fingerprint distance of a near copy to its group", flag_kind="near_duplicate",
       poisons_training=True, claim="faults.near_duplicate_distance",
       detects=("near_duplicate",)),
    _m("is_duplicate", _DUPLICATES, "rate", _F,
       "episodes that copy the kept member of their group", summary="duplicate_rate"),
    _m("has_non_finite", _SCORING, "rate", _F, "episodes with NaN/inf",
       summary="non_finite_episode_rate"),
    _m("is_flagged", _SCORING, "rate", _F, "episodes with verdict WARN or FAIL",
       summary="flagged_rate"),
)  # fmt: skip

_BY_NAME = {m.name: m for m in METRICS}

# metric a claim or check thresholds -> the flag kind users see
FLAG_KIND: dict[str, str] = {m.name: m.flag_kind for m in METRICS if m.flag_kind}
POISON_KINDS = frozenset(m.flag_kind for m in METRICS if m.flag_kind and m.poisons_training)
BENIGN_KINDS = frozenset(m.flag_kind for m in METRICS if m.flag_kind and not m.poisons_training)
# dataset metric name -> (per-episode source, unit, axis, description)
DATASET_METRICS: dict[str, tuple[str, str, str, str]] = {
    m.summary: (m.name, m.unit, m.axis, m.description) for m in METRICS if m.summary
}


def spec(name: str) -> MetricSpec:
    """The spec of per-episode metric ``name`` (KeyError naming the known ones)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no metric '{name}' in the registry; known: {sorted(_BY_NAME)}") from None


def detecting_flags(fault_kind: str) -> tuple[str, ...]:
    """Flag kinds that detect injected fault ``fault_kind`` (registry order: specific first)."""
    return tuple(m.flag_kind for m in METRICS if fault_kind in m.detects and m.flag_kind)


def registry_table() -> str:
    """The Markdown table of ``docs/metric-registry.md`` (one row per metric)."""
    rows = [
        "| metric | axis | unit | dataset mean | flag kind | poisons training | claim "
        "| parameters | kernel | description |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in METRICS:
        cells = [
            f"`{m.name}`",
            m.axis,
            m.unit or "—",
            f"`{m.summary}`" if m.summary else "—",
            f"`{m.flag_kind}`" if m.flag_kind else "—",
            ("yes" if m.poisons_training else "no") if m.flag_kind else "—",
            f"`{m.claim}`" if m.claim else "—",
            ", ".join(f"`{p}`" for p in m.parameters) or "—",
            f"`{m.kernel}`",
            m.description,
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"
