"""Out-and-backs nothing vouches for, and the episode's own step re-measured without them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, offsets_from_lengths
from calibra_engine.metrics._blocks import (
    Block,
    OrderStats,
    block_order_stats,
    finish_quantile,
    pair_order_stats,
    step_diff_rows,
)
from calibra_engine.metrics._columns import (
    Column,
    batch_shared,
    moving_step_key,
)
from calibra_engine.metrics._segments import memo
from calibra_engine.metrics.impulses import (
    least_median_of_others,
    left_out_steps,
    median_of_others,
    monotone_steps,
)
from calibra_engine.metrics.smoothness.scales import (
    OWN_JERK_QUANTILE,
    OWN_STEP_QUANTILE,
    SmoothnessScales,
    _abs_jerk,
)
from calibra_engine.metrics.smoothness.spike_events import _impulse_limits, _reversing_above


def _own_scales(
    batch: EpisodeBatch, values: Column, column: str, noise: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, d) each episode's median |Δ³x| (NaN as 0) and 95th percentile moving |Δx|.

    The median comes from :func:`smoothness_scales` when it measured this batch, the
    percentile from whoever measured it first (:func:`moving_step_key`); what is missing is
    measured in one pass over the blocks.
    """
    own_jerk = batch_shared(batch).get(("own_jerk", column))
    measured: dict[str, NDArray[np.float64]] = {}

    def measure() -> NDArray[np.float64]:
        measured.update(_measure_own(batch, values, noise, jerk=own_jerk is None, step=True))
        return measured["step"]

    key = moving_step_key(batch.offsets, noise, OWN_STEP_QUANTILE)
    own_step = memo(values.stored, key, measure)
    if own_jerk is None:
        if "jerk" not in measured:
            measured.update(_measure_own(batch, values, noise, jerk=True, step=False))
        own_jerk = measured["jerk"]
        batch_shared(batch)[("own_jerk", column)] = own_jerk
    return np.nan_to_num(own_jerk, nan=0.0), own_step


def _measure_own(
    batch: EpisodeBatch,
    values: Column,
    noise: NDArray[np.float64],
    *,
    jerk: bool,
    step: bool,
) -> dict[str, NDArray[np.float64]]:
    """The median |jerk| (``jerk``) and p95 moving |Δx| (``step``) per episode, (N, d)."""
    n_episodes, n_dims = batch.n_episodes, values.n_dims
    jerk_stats = OrderStats.empty(n_episodes, n_dims, (OWN_JERK_QUANTILE,))
    step_stats = OrderStats.empty(n_episodes, n_dims, (OWN_STEP_QUANTILE,))
    with np.errstate(invalid="ignore"):
        for block in values.blocks:
            rows = values.values(block)
            first = step_diff_rows(rows, block.offsets)
            if jerk:
                third = _abs_jerk(first, block.offsets)
                block_order_stats(third, block, jerk_stats, values.third_counts(block))
            if step:
                moving = np.abs(first, out=first)
                moving[~(moving > noise[:, None])] = np.nan  # as scales.moving_steps
                block_order_stats(moving, block, step_stats)
    out = {}
    if jerk:
        out["jerk"] = finish_quantile(jerk_stats, OWN_JERK_QUANTILE)
    if step:
        out["step"] = finish_quantile(step_stats, OWN_STEP_QUANTILE)
        out["step"].flags.writeable = False  # shared
    return out


def _dataset_vouch(pooled: SmoothnessScales, own_steps: float) -> NDArray[np.float64]:
    """(d, 1) ``own_steps`` x the least fast step :func:`_others_fast_step` can give.

    Floored as :func:`_impulse_limits`; it screens whole blocks before any episode's own
    value is looked up. +inf where the fast step is unknown (``large_step`` None) or the dim
    is static.
    """
    if pooled.large_step is None:
        return np.full((pooled.step.size, 1), np.inf)
    if pooled.episode_large_steps is None:
        least = pooled.large_step
    else:
        least = least_median_of_others(pooled.episode_large_steps)
    return _impulse_limits(pooled, own_steps, least[None, :]).T


def _others_fast_step(pooled: SmoothnessScales, own_step: NDArray[np.float64]) -> NDArray:
    """(n, d) the dataset fast step that vouches for these episodes' out-and-backs.

    The median of the *other* reference episodes' 95th-percentile moving steps
    (:func:`median_of_others` of ``pooled.episode_large_steps`` with ``own_step``, the
    episodes' own, (n, d)); ``large_step`` without the table. An episode whose
    out-and-backs are its 95th-percentile step would otherwise vouch for them through its
    own entry in the median.
    """
    if pooled.episode_large_steps is None:
        return np.broadcast_to(pooled.large_step, own_step.shape)
    return median_of_others(pooled.episode_large_steps, own_step)


@dataclass
class _Suspects:
    """Out-and-backs nothing vouches for, gathered block by block."""

    rows: list[NDArray[np.int64]]
    dims: list[NDArray[np.int64]]
    heights: list[NDArray[np.float64]]
    n_left: NDArray[np.int64]  # (N, d) steps left out of the episode's own scale
    n_moving: NDArray[np.int64]  # (N, d) moving steps (set for the episodes with suspects)
    rest: OrderStats  # moving |Δx| without the suspects' steps

    @staticmethod
    def empty(n_episodes: int, n_dims: int) -> _Suspects:
        """None gathered yet."""
        rest = OrderStats.empty(n_episodes, n_dims, (OWN_STEP_QUANTILE,))
        counts = np.zeros((n_episodes, n_dims), np.int64)
        return _Suspects([], [], [], counts, counts.copy(), rest)


def _vouched_by_episode(
    first: NDArray[np.float64],
    block: Block,
    candidate: NDArray[np.bool_],
    pooled: SmoothnessScales,
    own_steps: float,
    noise: NDArray[np.float64],
    own_step: NDArray[np.float64],
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.bool_]]:
    """``candidate`` less the out-and-backs its episode's largest monotone step or the other
    episodes' fast step (:func:`_others_fast_step`; ``own_step`` (N, d)) vouches for.

    Only the episodes holding a candidate are looked at (whole episodes, so no step is
    compared across an episode start: their first rows of Δx are NaN). Returns the kept
    candidates of those episodes (d, len(rows)), their block ``rows``, and which of the
    block's episodes they are (``has``).
    """
    starts = block.offsets[:-1]
    has = np.logical_or.reduceat(candidate.any(axis=0), starts)  # (episodes of the block,)
    lengths = block.lengths[has]
    rows = np.repeat(starts[has] - offsets_from_lengths(lengths)[:-1], lengths)
    rows += np.arange(rows.size)  # block rows of those episodes, in order
    sub = first[:, rows]
    steady = np.nan_to_num(monotone_steps(sub, noise), nan=0.0)
    monotone = np.maximum.reduceat(steady, offsets_from_lengths(lengths)[:-1], axis=1)
    episodes = block.episodes.start + np.flatnonzero(has)
    large = _others_fast_step(pooled, own_step[episodes])
    own_vouch = _impulse_limits(pooled, own_steps, np.fmax(monotone.T, large)).T
    kept = candidate[:, rows] & _reversing_above(sub, np.repeat(own_vouch, lengths, axis=1))
    return kept, rows, has


def _gather_suspects(
    first: NDArray[np.float64],
    block: Block,
    pooled: SmoothnessScales,
    own_steps: float,
    dataset_vouch: NDArray[np.float64],
    own_step: NDArray[np.float64],
    out: _Suspects,
) -> None:
    """Add the block's out-and-backs that nothing vouches for to ``out``.

    A suspect is above ``own_steps`` x both the other episodes' fast step
    (:func:`_others_fast_step`) and its episode's largest monotone step
    (:func:`~calibra_engine.metrics.impulses.monotone_steps`: a reach, a gripper closing),
    floored at a quantum. Those are only looked at in blocks with an out-and-back above the
    least dataset vouch (``dataset_vouch``, :func:`_dataset_vouch`; rare in clean data), and
    only in the episodes holding one (``own_step``: every episode's p95 moving step, (N, d)).
    """
    candidate = _reversing_above(first, dataset_vouch)
    if not candidate.any():
        return
    noise = np.zeros_like(pooled.step) if pooled.noise is None else pooled.noise
    kept, rows, has = _vouched_by_episode(
        first, block, candidate, pooled, own_steps, noise, own_step
    )
    if not kept.any():
        return
    dims, at = np.nonzero(kept)  # ``at``: position in ``rows``
    local = rows[at]
    size = np.abs(first)
    out.rows.append(local + block.rows.start)
    out.dims.append(dims)
    out.heights.append(np.minimum(size[dims, local], size[dims, local + 1]))
    with np.errstate(invalid="ignore"):
        moving = size > noise[:, None]
    left = left_out_steps(kept)  # never past an episode's end: its last sample is no suspect
    starts = offsets_from_lengths(block.lengths[has])[:-1]
    episodes = block.episodes.start + np.flatnonzero(has)
    out.n_left[episodes] = np.add.reduceat(left, starts, axis=1).T
    out.n_moving[episodes] = np.add.reduceat(moving[:, rows], starts, axis=1).T
    moving[:, rows] &= ~left
    size[~moving] = np.nan
    # only the suspects' own rows are read (_suspect_impulses): sort those, not the block
    episode = np.searchsorted(block.offsets[:-1], local, side="right") - 1
    pair_order_stats(size, block, episode, dims, out.rest)


def _suspect_impulses(
    batch: EpisodeBatch, pooled: SmoothnessScales, own_steps: float, found: _Suspects
) -> NDArray[np.int64]:
    """Rows of the suspects that exceed ``own_steps`` x the episode's own motion without them.

    The episode's own 95th-percentile moving step is measured again with every suspect's two
    steps left out, and only where the suspects' steps are at most half of the moving steps:
    where out-and-backs are most of a dim's motion (dither, sensor noise, an oscillation
    sampled coarsely) they are how it moves, and the plain own scale stands.
    """
    if not found.rows:
        return np.zeros(0, dtype=np.int64)
    rows, dims = np.concatenate(found.rows), np.concatenate(found.dims)
    rest = finish_quantile(found.rest, OWN_STEP_QUANTILE)
    limit = _impulse_limits(pooled, own_steps, rest)
    rare = 2 * found.n_left <= found.n_moving
    episode = np.searchsorted(batch.offsets, rows, side="right") - 1
    hit = rare[episode, dims] & (np.concatenate(found.heights) > limit[episode, dims])
    return rows[hit]
