"""Detection bench: do verdicts survive transforms a clean dataset must survive, and faults?

    python -m benchmarks.bench_detection [--quick] [--datasets NAME ...] [--json OUT]
    python -m benchmarks.bench_detection --probes   # held-out transforms, outside the targets

Every shared real dataset (``../shared/datasets``, or ``$CALIBRA_DATA_DIR``) goes through
transforms that do not change what the data *is* — quantizing actions to 0.1 and 1 unit,
radians <-> degrees, an appended static arm (constant dims with ±1 ULP float32 flicker), halving the
frame rate, shuffling episode order, a float64 pipeline (one-ULP float32 rounding noise),
random 30% subsets — and for each dataset x transform it measures:

- ``clean_change_pp``: percentage of episodes whose verdict differs from the untransformed
  audit (target <= 2 points). For subsets: episodes of the subset vs their full-dataset verdict
  (the target holds from ``MIN_SUBSET_EPISODES`` = 5 episodes; smaller subsets are printed).
- ``recall[kind]``: fraction of episodes with an injected fault (``calibra_engine.faultinject``)
  that carry a flag detecting it (target >= 95%; for duplicates and frozen blocks before the
  first motion see :func:`detected`). Faults go into at most 10% of the episodes
  per round (at least one), always into episodes that PASS the clean audit of that transform.
- ``untouched_change_pct``: percentage of the *other* episodes whose verdict changed when the
  faults were injected (target <= 1%).
- ``watch_agree_pct``: every episode from the 5th on, fed one at a time and in order through
  ``calibra watch``'s scorer (its reference refreshes included), vs the full audit (target
  >= 95%).

Nothing here is tuned: transforms and targets come from issue #11; rounds are seeded.
``--probes`` runs ``PROBE_TRANSFORMS`` instead (per-dim units and offsets, negation, double
frame rate, sensor noise, no state, float16, the actions as per-step deltas declared
``delta``), added after the detectors were settled and never used to choose a threshold
(docs/detection.md, "Held-out probes").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calibra_engine.audit import audit_batch  # noqa: E402
from calibra_engine.batch import EpisodeBatch, gripper_dims, offsets_from_lengths  # noqa: E402
from calibra_engine.faultinject import DETECTED_BY, FAULT_KINDS, inject_episodes  # noqa: E402

DATA_DIR = Path(os.environ.get("CALIBRA_DATA_DIR", REPO.parent / "shared" / "datasets"))

# name -> (path under DATA_DIR, action units). Units only decide how "quantize to 0.1 / 1
# unit" reads: for radian data it is applied in degrees (the reported breakage: joint
# commands in degrees quantized to 0.1); normalized delta commands in [-1, 1] are not
# quantized (1 unit is the whole command range).
DATASETS = {
    "so101_record_test": ("so101_record_test", "deg"),
    "g1_inspire": ("g1_inspire_lerobot", "rad"),
    "so101_bimanual_cloth": ("so101_bimanual_cloth/dataset", "ticks"),
    "piper_pickplace": ("piper_act_pickplace/dataset", "deg"),
    "robosuite": ("robosuite_v1.0.1/robosuite/models/assets/demonstrations", "delta"),
}

# robosuite ships one demo per task: five episodes of five different tasks are no dataset a
# fault could be relative to (length fences, near copies, "moves in 90% of the others"), so
# only the clean transforms and watch are measured there
NO_FAULTS = {"robosuite"}

TARGETS = {"clean_change_pp": 2.0, "recall": 0.95, "untouched_change_pct": 1.0, "watch": 95.0}
# The smallest subset whose verdicts the subset target is held to. A length fence (Q1 -
# 1.5 IQR, linear-interpolated quartiles) is relative to the *other* episodes only when Q1,
# at rank 0.25 (n - 1), is not set by the shortest episode alone: n >= 5. It is also where
# the issue starts holding watch to the full audit (a reference of 4 episodes for the 5th).
# A 30% subset of fewer than 17 episodes is smaller; its number is still measured and printed.
MIN_SUBSET_EPISODES = 5
DUPLICATE_KINDS = ("near_duplicate", "exact_duplicate")


@dataclass(frozen=True)
class Transformed:
    """A transformed batch and, per new episode position, its original position."""

    batch: EpisodeBatch
    source_position: np.ndarray


def _with_action(batch: EpisodeBatch, action: np.ndarray, **changes: object) -> EpisodeBatch:
    return replace(batch, action=np.asarray(action, np.float32), extras={}, **changes)


def _identity(batch, rng, units):
    return Transformed(_with_action(batch, batch.action), np.arange(batch.n_episodes))


def _quantize(step: float) -> Callable:
    def transform(batch, rng, units):
        values = batch.action.astype(np.float64)
        if units == "rad":
            values = np.degrees(values)
        quantized = np.round(values / step) * step
        return Transformed(_with_action(batch, quantized), np.arange(batch.n_episodes))

    return transform


def _unit_change(batch, rng, units):
    values = batch.action.astype(np.float64)
    values = np.degrees(values) if units == "rad" else np.radians(values)
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _static_arm(batch, rng, units):
    """Six appended dims: fixed values with float32 flicker (±1 ULP on half the steps)."""
    n_dims = 6
    level = rng.uniform(-2.0, 2.0, n_dims) * np.nanmax(np.abs(batch.action)).clip(1e-3)
    static = np.repeat(level[None, :].astype(np.float32), batch.n_steps, axis=0)
    flicker = rng.random(static.shape) < 0.5
    toward = np.where(rng.random(static.shape) < 0.5, np.inf, -np.inf).astype(np.float32)
    static[flicker] = np.nextafter(static[flicker], toward[flicker])
    names = (*batch.action_names, *(f"static_{k}" for k in range(n_dims)))
    action = np.concatenate([batch.action, static], axis=1)
    return Transformed(_with_action(batch, action, action_names=names), np.arange(batch.n_episodes))


def _half_fps(batch, rng, units):
    keep = (batch.step_in_episode % 2) == 0
    lengths = np.bincount(batch.step_episode_position[keep], minlength=batch.n_episodes)
    fps = None if batch.fps_hz is None else batch.fps_hz / 2
    out = replace(
        batch,
        action=batch.action[keep],
        state=None if batch.state is None else batch.state[keep],
        timestamp_s=batch.timestamp_s[keep],
        offsets=offsets_from_lengths(lengths),
        fps_hz=fps,
        extras={},
    )
    return Transformed(out, np.arange(batch.n_episodes))


def _shuffle(batch, rng, units):
    order = rng.permutation(batch.n_episodes)
    return Transformed(replace(batch.select(order), extras={}), order)


def _float64_pipeline(batch, rng, units):
    """One-ULP float32 rounding noise on half the values (a float64 pipeline saved as float32)."""
    values = batch.action.copy()
    flip = rng.random(values.shape) < 0.5
    direction = np.where(rng.random(values.shape) < 0.5, np.inf, -np.inf).astype(np.float32)
    values[flip] = np.nextafter(values[flip], direction[flip])
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _subset(batch, rng, units):
    n_keep = max(2, round(0.3 * batch.n_episodes))
    chosen = np.sort(rng.choice(batch.n_episodes, n_keep, replace=False))
    return Transformed(replace(batch.select(chosen), extras={}), chosen)


def _per_dim_units(batch, rng, units):
    """Every other dim in milli-units (x1000), every dim shifted by up to 50 of its stds."""
    values = batch.action.astype(np.float64)
    factor = np.where(np.arange(values.shape[1]) % 2 == 0, 1000.0, 1.0)
    spread = np.nanstd(values, axis=0).clip(1e-6)
    values = values * factor + rng.uniform(-50, 50, values.shape[1]) * spread * factor
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _negate(batch, rng, units):
    return Transformed(
        _with_action(batch, -batch.action.astype(np.float64)), np.arange(batch.n_episodes)
    )


def _double_fps(batch, rng, units):
    """Twice the frame rate: a linearly interpolated step between every two (state dropped)."""
    lengths = np.diff(batch.offsets)
    offsets = offsets_from_lengths(2 * lengths - 1)
    n_steps = int(offsets[-1])
    step = batch.step_in_episode
    position = batch.step_episode_position
    original = offsets[:-1][position] + 2 * step
    pair = np.flatnonzero(step[1:] > 0)  # rows r, r + 1 of one episode
    middle = original[pair] + 1
    action = np.empty((n_steps, batch.action.shape[1]))
    action[original] = batch.action
    action[middle] = 0.5 * (batch.action[pair].astype(np.float64) + batch.action[pair + 1])
    timestamp = np.empty(n_steps)
    timestamp[original] = batch.timestamp_s
    timestamp[middle] = 0.5 * (batch.timestamp_s[pair] + batch.timestamp_s[pair + 1])
    out = replace(
        batch,
        action=action.astype(np.float32),
        state=None,
        timestamp_s=timestamp,
        offsets=offsets,
        fps_hz=None if batch.fps_hz is None else batch.fps_hz * 2,
        extras={},
    )
    return Transformed(out, np.arange(batch.n_episodes))


def _sensor_noise(batch, rng, units):
    """Gaussian noise of 0.1% of each dim's IQR (its full range where the IQR is 0)."""
    values = batch.action.astype(np.float64)
    q25, q75 = np.nanpercentile(values, [25, 75], axis=0)
    spread = np.where(q75 > q25, q75 - q25, np.nanmax(values, 0) - np.nanmin(values, 0))
    values = values + rng.normal(size=values.shape) * 1e-3 * spread
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _no_state(batch, rng, units):
    return Transformed(
        replace(_with_action(batch, batch.action), state=None), np.arange(batch.n_episodes)
    )


def _float16(batch, rng, units):
    values = batch.action.astype(np.float16).astype(np.float64)
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _as_deltas(batch, rng, units):
    """Per-step deltas of every non-gripper dim (0 at each episode's start), declared ``delta``.

    What a spacemouse/gamepad/VR-delta recording of the same motion would store; the gripper
    stays an open/close target, as under robosuite's OSC. Clean verdicts only (an injected
    frozen or zeroed block is holding still under delta control, not a fault).
    """
    values = batch.action.astype(np.float64)
    deltas = np.zeros_like(values)
    deltas[1:] = values[1:] - values[:-1]
    deltas[batch.offsets[:-1][batch.lengths > 0]] = 0.0
    gripper = gripper_dims(batch.action_names)
    deltas[:, gripper] = values[:, gripper]
    moved = _with_action(batch, deltas, source=replace(batch.source, control="delta"))
    return Transformed(moved, np.arange(batch.n_episodes))


def _angle_wrap(batch, rng, units):
    """Every non-gripper dim as an angle hovering at the cut: x - median + half a turn, wrapped.

    An end effector's roll near ±π (a top-down grasp) stored in [-π, π): each excursion below
    the median crosses the cut and jumps a whole turn (2π, or 360 for degree data).
    """
    values = batch.action.astype(np.float64)
    period = 2 * np.pi if units == "rad" else 360.0
    dims = np.setdiff1d(np.arange(values.shape[1]), gripper_dims(batch.action_names))
    shifted = values[:, dims] - np.nanmedian(values[:, dims], axis=0) + period / 2
    values[:, dims] = (shifted + period / 2) % period - period / 2
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _rotation_vector(batch, rng, units):
    """Three joint dims read as Euler angles of a gripper pointing down, stored as rotation vectors.

    The rotation is a half turn about x composed with the dims' own motion (in radians), and
    scipy's ``as_rotvec`` keeps its angle in [0, π], so the stored vector switches to its
    other name whenever the wobble passes the half turn: robomimic's absolute axis-angle
    actions of a top-down grasp, with real teleop motion.
    """
    from scipy.spatial.transform import Rotation

    values = batch.action.astype(np.float64)
    dims = np.setdiff1d(np.arange(values.shape[1]), gripper_dims(batch.action_names))[:3]
    angles = values[:, dims] - np.nanmedian(values[:, dims], axis=0)
    if units == "deg":
        angles = np.radians(angles)
    down = Rotation.from_rotvec([np.pi, 0.0, 0.0])
    values[:, dims] = (down * Rotation.from_euler("xyz", np.nan_to_num(angles))).as_rotvec()
    return Transformed(_with_action(batch, values), np.arange(batch.n_episodes))


def _second_task(batch, rng, units):
    """A tenth of the episodes recorded as another task: played backwards (another end
    state), 2.5x faster (interpolated), ``task_index`` 1; the rest task 0. A multi-task
    dataset's minority task (docs/metrics.md, "Task structure"); a task of fewer than 5
    episodes (datasets under 50 episodes) keeps the pooled reference by design.
    """
    n_episodes = batch.n_episodes
    other = set(rng.choice(n_episodes, max(1, n_episodes // 10), replace=False).tolist())
    actions, stamps = [], []
    for position in range(n_episodes):  # a loop over episodes: bench code
        rows = slice(batch.offsets[position], batch.offsets[position + 1])
        action, stamp = batch.action[rows].astype(np.float64), batch.timestamp_s[rows]
        if position in other and len(action) > 2:
            n_new = max(2, round((len(action) - 1) / 2.5) + 1)
            grid = np.linspace(0, len(action) - 1, n_new)
            reverse = action[::-1]
            action = np.stack(
                [
                    np.interp(grid, np.arange(len(action)), reverse[:, d])
                    for d in range(action.shape[1])
                ],
                axis=1,
            )
            stamp = stamp[0] + (grid / 2.5) * np.median(np.diff(stamp))
        actions.append(action)
        stamps.append(stamp)
    tasks = np.array([1 if p in other else 0 for p in range(n_episodes)], np.int64)
    out = replace(
        batch,
        action=np.concatenate(actions).astype(np.float32),
        state=None,
        timestamp_s=np.concatenate(stamps),
        offsets=offsets_from_lengths([len(a) for a in actions]),
        task_index=tasks,
        extras={},
    )
    return Transformed(out, np.arange(n_episodes))


CLEAN_ONLY_TRANSFORMS = {"as_deltas"}  # no fault rounds: see _as_deltas

# Held out: transforms outside issue #11's list, run with --probes and never used to choose a
# threshold; their table in docs/detection.md ("Held-out probes") records what breaks.
PROBE_TRANSFORMS: dict[str, Callable] = {
    "per_dim_units": _per_dim_units,
    "negate": _negate,
    "double_fps": _double_fps,
    "sensor_noise": _sensor_noise,
    "no_state": _no_state,
    "float16": _float16,
    "as_deltas": _as_deltas,
    "angle_wrap": _angle_wrap,
    "second_task": _second_task,
    "rotation_vector": _rotation_vector,
}

TRANSFORMS: dict[str, Callable] = {
    "identity": _identity,
    "quantize_0.1": _quantize(0.1),
    "quantize_1": _quantize(1.0),
    "rad<->deg": _unit_change,
    "static_arm": _static_arm,
    "half_fps": _half_fps,
    "shuffle": _shuffle,
    "float64_ulp": _float64_pipeline,
    "subset_30%": _subset,
}


def applies(transform: str, units: str) -> bool:
    """Whether ``transform`` is meaningful for data in ``units`` (see DATASETS)."""
    if transform.startswith("quantize"):
        return units in ("deg", "rad", "ticks")
    if transform in ("angle_wrap", "rotation_vector"):
        return units in ("deg", "rad")  # angles; ticks and OSC deltas do not wrap
    if transform == "as_deltas":
        return units != "delta"  # robosuite's commands are deltas already
    return True


def load(name: str) -> EpisodeBatch:
    """Load bench dataset ``name`` (robosuite: every single-arm file with a 7-D action)."""
    from calibra_engine.batch import concat_batches
    from calibra_engine.formats.detect import load_dataset

    relative, _ = DATASETS[name]
    path = DATA_DIR / relative
    if name != "robosuite":
        return load_dataset(path)
    batches = [load_dataset(p) for p in sorted(path.glob("*/panda/demo.hdf5"))]
    batches = [replace(b, extras={}, state=None) for b in batches if b.action.shape[1] == 7]
    merged = concat_batches(batches)
    return replace(merged, episode_index=np.arange(merged.n_episodes))


def _verdicts(batch: EpisodeBatch) -> tuple[np.ndarray, list[set[str]]]:
    report = audit_batch(batch, dataset_metrics=False)
    return report.verdicts, [{f.kind for f in e.flags} for e in report.episodes]


def _first_motion_step(action: np.ndarray) -> int:
    """First step whose command differs from the one before beyond float32 rounding."""
    from calibra_engine.metrics.scales import noise_floor

    with np.errstate(invalid="ignore"):
        change = np.abs(np.diff(action.astype(np.float64), axis=0)) > noise_floor(action)
    moving = np.flatnonzero(change.any(axis=1))
    return int(moving[0]) + 1 if moving.size else action.shape[0]


def detected(report, position: int, kind: str, twin: int | None, block: tuple[int, int]) -> bool:
    """Whether ``report`` detects the fault of ``kind`` injected at episode ``position``.

    A flag of ``faultinject.DETECTED_BY[kind]`` on the episode detects it, with two rules
    for faults whose injected episode cannot be told apart from an unfaulted one:

    - a duplicate (``twin`` is its source's position) is detected when the injected episode
      and its source are members of one duplicate group: the group flags every member but
      the one it keeps, and for an exact copy (or a near copy of the same quality) the two
      are indistinguishable, so which one is kept is a tie (broken by lower position,
      ``audit/duplicates.py``), not a miss;
    - a frozen block that begins before the episode first moves (``block`` is its start and
      stop step; the bench passes it only then) is a longer idle start, data identical to
      an operator who started later: it is detected by an ``idle`` flag whose trim range
      runs from step 0 through the block.
    """
    flags = report.episodes[position].flags
    if {f.kind for f in flags} & set(DETECTED_BY[kind]):
        return True
    if kind in DUPLICATE_KINDS and twin is not None:
        pair = {
            int(report.episodes[position].episode_index),
            int(report.episodes[twin].episode_index),
        }
        return any(pair <= set(g.members) for g in report.duplicate_groups)
    if kind == "frozen_block" and block[0] >= 0:
        return any(
            f.kind == "idle" and any(s == 0 and e >= block[1] - 1 for s, e in f.steps)
            for f in flags
        )
    return False


def _inject(batch: EpisodeBatch, plan: dict[int, str], twins: dict[int, int], seed: int):
    """The batch with ``plan``'s faults injected, and per faulted position its fault's steps.

    The steps are the injected (start, stop) of a frozen block that begins before the
    episode first moves (see :func:`detected`), (-1, -1) for every other fault.
    """
    result = inject_episodes(batch, plan, twins, seed=seed)
    blocks = {}
    for position, injected in result.injected.items():
        source = batch.action[batch.episode_rows(position)]
        early = injected.kind == "frozen_block" and injected.steps[0] < _first_motion_step(source)
        blocks[position] = injected.steps if early else (-1, -1)
    return result.batch, blocks


@dataclass
class FaultTally:
    """Hits and totals per fault kind, and the untouched-verdict changes."""

    hits: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FAULT_KINDS, 0))
    totals: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FAULT_KINDS, 0))
    changed: int = 0
    untouched: int = 0
    misses: list[tuple[int, str]] = field(default_factory=list)


def fault_rounds(
    batch: EpisodeBatch, verdicts: np.ndarray, *, per_kind: int, seed: int
) -> FaultTally:
    """Inject every fault kind ``per_kind`` times, <= 10% of the episodes per round."""
    tally = FaultTally()
    rng = np.random.default_rng(seed)
    passing = np.flatnonzero(verdicts == "PASS")
    per_round = max(1, batch.n_episodes // 10)
    kinds_here = [
        k for k in FAULT_KINDS if not (k == "timestamp_jitter" and batch.timestamps_synthesized)
    ]  # synthesized stamps are rebuilt from fps by the adapter: jitter cannot exist there
    queue = [k for k in kinds_here for _ in range(per_kind)]
    rng.shuffle(queue)
    if batch.n_episodes < 3 or passing.size < 2:
        return tally
    for start in range(0, len(queue), per_round):
        kinds = queue[start : start + per_round]
        candidates = passing[passing >= 1]
        chosen = rng.choice(candidates, size=min(len(kinds), candidates.size), replace=False)
        plan = {int(p): k for p, k in zip(chosen, kinds, strict=False)}
        untouched = np.setdiff1d(passing, chosen)
        twins = {}
        for position, kind in plan.items():
            if kind in DUPLICATE_KINDS:
                earlier = untouched[untouched < position]
                twins[position] = int(rng.choice(earlier if earlier.size else untouched))
        injected, blocks = _inject(batch, plan, twins, seed=seed * 1000 + start)
        report = audit_batch(injected, dataset_metrics=False)
        new_verdicts = report.verdicts
        for position, kind in plan.items():
            tally.totals[kind] += 1
            hit = detected(report, position, kind, twins.get(position), blocks[position])
            tally.hits[kind] += hit
            if not hit:
                tally.misses.append((position, kind))
        others = np.setdiff1d(np.arange(batch.n_episodes), chosen)
        others = np.setdiff1d(others, list(twins.values()))  # a copied original may be regrouped
        tally.changed += int((new_verdicts[others] != verdicts[others]).sum())
        tally.untouched += others.size
    return tally


def watch_agreement(batch: EpisodeBatch, verdicts: np.ndarray) -> float:
    """Percent of episodes k >= 4 whose ``calibra watch`` verdict equals the full audit's.

    The episodes go, one at a time and in order, through the watch driver itself
    (:class:`~calibra_engine.watch.scorer.IncrementalScorer`, its reference refreshes and
    duplicate index included), not a model of it; every episode from the 5th on counts.
    """
    from calibra_engine.watch.scorer import IncrementalScorer

    if batch.n_episodes <= 4:
        return float("nan")
    scorer = IncrementalScorer()
    watched = np.array(
        [scorer.score(batch.select([k]))[0].result.verdict for k in range(batch.n_episodes)]
    )
    return 100.0 * float((watched[4:] == np.asarray(verdicts)[4:]).mean())


def run_cell(
    batch: EpisodeBatch,
    base_verdicts: np.ndarray,
    transform: str,
    units: str,
    *,
    seed: int = 0,
    per_kind: int = 2,
    subset_rounds: int = 5,
    faults: bool = True,
    watch: bool = True,
) -> dict:
    """Every measure of one dataset x transform cell (see the module docstring)."""
    rng = np.random.default_rng(seed)
    rounds = subset_rounds if transform == "subset_30%" else 1
    changed = total = 0
    for _ in range(rounds):
        moved = {**TRANSFORMS, **PROBE_TRANSFORMS}[transform](batch, rng, units)
        verdicts, _ = _verdicts(moved.batch)
        changed += int((verdicts != base_verdicts[moved.source_position]).sum())
        total += moved.batch.n_episodes
    row: dict = {"clean_change_pp": 100.0 * changed / total, "episodes": int(total)}
    if transform == "subset_30%" and moved.batch.n_episodes < MIN_SUBSET_EPISODES:
        row["clean_target_na"] = f"{moved.batch.n_episodes}-episode subsets"
    if faults:
        tally = fault_rounds(moved.batch, verdicts, per_kind=per_kind, seed=seed)
        row["recall"] = {k: tally.hits[k] / tally.totals[k] for k in FAULT_KINDS if tally.totals[k]}
        row["untouched_change_pct"] = (
            100.0 * tally.changed / tally.untouched if tally.untouched else float("nan")
        )
        row["misses"] = tally.misses
    if watch:
        row["watch_agree_pct"] = watch_agreement(moved.batch, verdicts)
    return row


def missed_targets(row: dict) -> list[str]:
    """Human-readable list of the targets a cell misses."""
    out = []
    if row["clean_change_pp"] > TARGETS["clean_change_pp"]:
        if "clean_target_na" in row:
            out.append(
                f"(clean change {row['clean_change_pp']:.1f} pp on {row['clean_target_na']}: "
                f"below {MIN_SUBSET_EPISODES} episodes, target n/a)"
            )
        else:
            out.append(f"clean change {row['clean_change_pp']:.1f} pp")
    for kind, recall in row.get("recall", {}).items():
        if recall < TARGETS["recall"]:
            out.append(f"recall {kind} {recall:.2f}")
    if row.get("untouched_change_pct", 0.0) > TARGETS["untouched_change_pct"]:
        out.append(f"untouched change {row['untouched_change_pct']:.1f}%")
    watch = row.get("watch_agree_pct", float("nan"))
    if np.isfinite(watch) and watch < TARGETS["watch"]:
        out.append(f"watch {watch:.0f}%")
    return out


def _format_row(name: str, transform: str, row: dict) -> str:
    recall = row.get("recall", {})
    worst = min(recall.values()) if recall else float("nan")
    return (
        f"| {name} | {transform} | {row['clean_change_pp']:.1f} | {worst:.2f} | "
        f"{row.get('untouched_change_pct', float('nan')):.1f} | "
        f"{row.get('watch_agree_pct', float('nan')):.0f} | "
        f"{'; '.join(missed_targets(row)) or 'all met'} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one fault round per kind")
    parser.add_argument("--datasets", nargs="*", default=list(DATASETS))
    parser.add_argument("--transforms", nargs="*", default=None, help="default: all of the issue's")
    parser.add_argument(
        "--probes",
        action="store_true",
        help="the held-out transforms instead (PROBE_TRANSFORMS: outside the issue's targets)",
    )
    parser.add_argument("--json", type=Path, help="write every cell as JSON")
    args = parser.parse_args(argv)
    if args.transforms is None:
        args.transforms = list(PROBE_TRANSFORMS if args.probes else TRANSFORMS)
    per_kind = 1 if args.quick else 3
    print("| dataset | transform | clean Δ pp | worst recall | untouched Δ % | watch % | missed |")
    print("|---|---|---|---|---|---|---|")
    cells = {}
    for name in args.datasets:
        started = time.perf_counter()
        batch = load(name)
        units = DATASETS[name][1]
        base, _ = _verdicts(_identity(batch, None, units).batch)
        for transform in args.transforms:
            if not applies(transform, units):
                continue
            row = run_cell(
                batch,
                base,
                transform,
                units,
                per_kind=per_kind,
                faults=name not in NO_FAULTS and transform not in CLEAN_ONLY_TRANSFORMS,
            )
            cells[f"{name}/{transform}"] = row
            print(_format_row(name, transform, row), flush=True)
        print(f"<!-- {name}: {time.perf_counter() - started:.0f} s -->", flush=True)
    if args.json:
        args.json.write_text(json.dumps(cells, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
