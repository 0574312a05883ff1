"""Scales a spike detector can trust: medians known with confidence, impulses left out.

Two rules of ``metrics.smoothness`` (issue #11), kept apart from its blocked kernels:

- :func:`median_upper_bound`: a dataset scale is the distribution-free upper confidence
  bound of the median over episodes, not the sample median. A reference of 4 episodes that
  happen to move a dimension gently (watch mode, the start of a recording) cannot tell that
  the dataset's typical motion is faster; the bound is the largest of those 4, and it tends
  to the median as episodes arrive (rank ~ n/2 + 0.34 sqrt(n) at 75%).
- :func:`monotone_steps` / :func:`left_out_steps`: an out-and-back (one sample beyond both
  neighbours) is judged against the episode's own motion *without the suspects*, so three
  impulses on a dimension that moves in only 30 steps cannot vouch for one another by
  inflating the episode's own 95th-percentile step.
- :func:`median_of_others`: the dataset's fast step that vouches for an episode's
  out-and-backs is the median over the *other* episodes (leave-one-out), so those
  out-and-backs cannot vouch for themselves through the episode's own entry in the median
  either (a 4-episode dataset: one of four values, up to half the median's rank gap).

Arrays are blocks of whole episodes held as (d, n_rows), as in ``metrics._blocks``.
"""

from __future__ import annotations

import math
from functools import lru_cache
from statistics import NormalDist

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SCALE_CONFIDENCE",
    "least_median_of_others",
    "left_out_steps",
    "median_of_others",
    "median_rank",
    "median_upper_bound",
    "monotone_steps",
]

# one-sided confidence of a dataset scale's upper bound: the lowest conventional level at which
# the bound of a 4-episode reference (watch scores from the 5th episode) is the largest of the
# four, P(Bin(4, 1/2) <= 2) = 0.69 < 0.75 <= 0.94 = P(Bin(4, 1/2) <= 3)
SCALE_CONFIDENCE = 0.75
EXACT_BINOMIAL_MAX = 2000  # exact binomial ranks up to this many episodes, normal beyond


@lru_cache(maxsize=256)  # a pure function of its arguments; the kernels ask for few n
def median_rank(n_values: int, confidence: float = SCALE_CONFIDENCE) -> int:
    """0-based rank k of the sorted sample whose value bounds the median from above.

    The smallest k with P(Binomial(n, 1/2) <= k) >= ``confidence``: at least that often
    the population median lies below the (k+1)-th smallest of n independent values
    (the order-statistic confidence bound of a median; Hollander & Wolfe 1999, §3.6).
    Exact up to ``EXACT_BINOMIAL_MAX`` values, normal approximation beyond; at most n - 1.
    """
    if n_values <= 1:
        return 0
    if n_values <= EXACT_BINOMIAL_MAX:
        k = np.arange(n_values + 1)
        log_pmf = (
            math.lgamma(n_values + 1)
            - np.array([math.lgamma(i + 1) + math.lgamma(n_values - i + 1) for i in k])
            - n_values * math.log(2.0)
        )
        cdf = np.cumsum(np.exp(log_pmf))
        rank = int(np.searchsorted(cdf, confidence - 1e-12))
    else:
        z = NormalDist().inv_cdf(confidence)
        rank = math.ceil(n_values / 2 + z * math.sqrt(n_values) / 2 - 0.5)
    return min(rank, n_values - 1)


def median_upper_bound(
    per_episode: NDArray[np.float64], confidence: float = SCALE_CONFIDENCE
) -> NDArray[np.float64]:
    """Upper confidence bound of the median over axis 0, ignoring NaN, shape (d,).

    Parameters
    ----------
    per_episode : ndarray of shape (n_episodes, d)
        One statistic per episode and dim (NaN: unknown for that episode).
    confidence : float, default=SCALE_CONFIDENCE

    Returns
    -------
    ndarray of shape (d,)
        The :func:`median_rank`-th smallest finite value of each column; NaN where a column
        has none. An order statistic: one episode moves it by at most one rank (bounded
        influence, like the median it bounds).
    """
    values = np.asarray(per_episode, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    finite = np.isfinite(values)
    counts = finite.sum(axis=0)
    ordered = np.sort(np.where(finite, values, np.inf), axis=0)
    out = np.full(values.shape[1], np.nan)
    for n_values in np.unique(counts[counts > 0]).tolist():
        dims = counts == n_values
        out[dims] = ordered[median_rank(int(n_values), confidence), dims]
    return out


def median_of_others(ordered: NDArray[np.float64], own: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per episode and dim, the median of a reference column without the episode's own value.

    Parameters
    ----------
    ordered : ndarray of shape (n_reference, d)
        One statistic per reference episode, each column sorted ascending, NaN (unknown)
        last (``np.sort(per_episode, axis=0)``).
    own : ndarray of shape (n_episodes, d)
        The same statistic of the episodes being judged.

    Returns
    -------
    ndarray of shape (n_episodes, d)
        The median of column j with one value equal to ``own[e, j]`` left out (leave-one-out:
        the episode's own entry when it is part of the reference; an equal value of another
        episode otherwise, which moves the median by at most one rank, as any one episode
        can). The plain median where ``own`` is not in the column, is NaN, or is the
        column's only finite value; NaN where the column has none.
    """
    ordered = np.asarray(ordered, dtype=np.float64)
    own = np.asarray(own, dtype=np.float64)
    out = np.empty(own.shape)
    for j in range(ordered.shape[1]):  # loop over dims only (d is small); vectorized over episodes
        out[:, j] = _median_without(_finite_part(ordered[:, j]), own[:, j])
    return out


def _finite_part(column: NDArray[np.float64]) -> NDArray[np.float64]:
    """The finite values of a sorted column (NaN and +inf sort last; these are magnitudes)."""
    return column[: int(np.searchsorted(column, np.inf, side="left"))]


def _sorted_median(column: NDArray[np.float64]) -> float:
    """Median of a sorted finite column (NaN when empty), as ``np.median``."""
    n = column.size
    if n == 0:
        return float("nan")
    if n % 2:
        return float(column[n // 2])
    return float(0.5 * (column[n // 2 - 1] + column[n // 2]))


def least_median_of_others(ordered: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per dim, the least value :func:`median_of_others` can take on ``ordered``, shape (d,).

    Leaving out a value above the median: the lower middle value of an even count, the mean
    of the two values below the middle of an odd one (the plain median when a column holds
    fewer than 2 finite values; NaN when none). No own value gives less, so it screens
    whole blocks before any episode's own value is looked up.
    """
    ordered = np.asarray(ordered, dtype=np.float64)
    out = np.full(ordered.shape[1], np.nan)
    for j in range(ordered.shape[1]):  # loop over dims only
        column = _finite_part(ordered[:, j])
        n = column.size
        if n < 2:
            out[j] = _sorted_median(column)
        elif n % 2 == 0:
            out[j] = column[n // 2 - 1]
        else:
            out[j] = 0.5 * (column[(n - 3) // 2] + column[(n - 1) // 2])
    return out


def _median_without(column: NDArray[np.float64], own: NDArray[np.float64]) -> NDArray:
    """:func:`median_of_others` of one sorted finite ``column`` (n,) for values ``own`` (N,)."""
    n = column.size
    if n == 0:
        return np.full(own.shape, np.nan)
    plain = _sorted_median(column)
    at = np.searchsorted(column, own)  # NaN searches to n
    present = (at < n) & (column[np.minimum(at, n - 1)] == own) & (n >= 2)
    m = n - 1  # values left after leaving one out

    def rank(j: int) -> NDArray[np.float64]:
        # j-th smallest of the column without the value at ``at`` (vectorized over own)
        return column[np.where(j < at, j, np.minimum(j + 1, n - 1))]

    if m % 2:
        others = rank(m // 2)
    else:
        others = 0.5 * (rank(m // 2 - 1) + rank(m // 2)) if m else np.full(own.shape, plain)
    return np.where(present, others, plain)


def monotone_steps(first: NDArray[np.float64], noise: NDArray[np.float64]) -> NDArray[np.float64]:
    """|Δx| of moving steps that neither neighbouring step reverses, else NaN, (d, n_rows).

    ``first`` holds Δx with NaN on each episode's first row, so no step is compared across
    an episode start. A change within ``noise`` (float32 rounding) is no step and no
    reversal. The largest such step per episode is motion nobody disputes: a reach, a
    gripper closing; an out-and-back's own two steps are never in it.
    """
    with np.errstate(invalid="ignore"):
        step = np.where(np.abs(first) > noise[:, None], first, 0.0)  # NaN rows: 0
        turn = step[:, 1:] * step[:, :-1] < 0
    reversed_ = np.zeros(first.shape, dtype=bool)
    reversed_[:, 1:] |= turn
    reversed_[:, :-1] |= turn
    out = np.abs(first)
    out[reversed_ | ~(out > noise[:, None])] = np.nan
    return out


def left_out_steps(suspect: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The steps of the out-and-backs marked in ``suspect`` (d, n_rows): into t and t + 1.

    Row t of Δx is the step into sample t; the out-and-back at t is the step into it and
    the step out of it (row t + 1, the same episode: a suspect is never an episode's last
    sample, whose height is NaN).
    """
    out = suspect.copy()
    out[:, 1:] |= suspect[:, :-1]
    return out
