"""Incremental scoring: each new episode against the reference of the dataset recorded so far.

:class:`IncrementalScorer` keeps the episodes so far (one concatenated ``EpisodeBatch`` plus
the batches added since), an :class:`~calibra_engine.audit.AuditReference` measured on them,
and a :class:`~calibra_engine.watch.neighbors.FingerprintIndex`. A new batch (usually one
episode) is scored with ``audit_batch(new, reference=ref, dataset_metrics=False)``: only
per-episode metrics, never dataset-level ones on a single episode, never the whole pipeline.
The duplicate flags of the audit only see the new batch, so the scorer adds the nearest
*earlier* episode from the index and raises the near/exact-duplicate flags from the same
claims.

Reference refresh: when the dataset grew by ``refresh_growth_rate`` (25%) since the last
refresh or ``refresh_every_n`` (20) episodes arrived, whichever comes first, the reference
is re-measured on the dataset so far including the new batch (on an evenly spaced subset of
at most ``max_reference_episodes`` episodes, which bounds the refresh cost at ~0.7 s for
300-step episodes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.batch import EpisodeBatch, concat_batches
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.reports import VERDICT_RANK, EpisodeResult, Flag
from calibra_engine.watch.advice import fill_advice
from calibra_engine.watch.neighbors import FingerprintIndex

__all__ = ["EpisodeScore", "IncrementalScorer", "WatchSummary"]

_DUPLICATE_KINDS = ("near_duplicate", "exact_duplicate")


@dataclass(frozen=True)
class EpisodeScore:
    """Verdict, flags and per-episode metric values of one scored episode.

    ``content_hash`` is the 64-bit hash of the episode's float32 actions in hex (the log's
    restart key).
    """

    result: EpisodeResult
    values: dict[str, float]
    content_hash: str


@dataclass(frozen=True)
class WatchSummary:
    """Running summary: verdict counts and the dataset-level jerk spike rate so far with CI."""

    n_episodes: int
    verdict_counts: dict[str, int]
    jerk_spike_rate: float
    jerk_spike_rate_ci95: tuple[float, float]

    def to_dict(self) -> dict:
        """JSON form (NaN becomes null)."""
        low, high = self.jerk_spike_rate_ci95
        return {
            "episodes": self.n_episodes,
            "verdicts": dict(self.verdict_counts),
            "jerk_spike_rate": _number(self.jerk_spike_rate),
            "jerk_spike_rate_ci95": [_number(low), _number(high)],
        }


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


class IncrementalScorer:
    """Scores episodes one batch at a time against the dataset so far.

    Parameters
    ----------
    claims : ClaimSet or None, default=None
        Thresholds and advice templates; the registry in ``claims/`` when None.
    refresh_growth_rate : float, default=0.25
    refresh_every_n : int, default=20
    max_reference_episodes : int, default=2000
    """

    def __init__(
        self,
        *,
        claims: ClaimSet | None = None,
        refresh_growth_rate: float = 0.25,
        refresh_every_n: int = 20,
        max_reference_episodes: int = 2000,
    ) -> None:
        self.claims = load_claims() if claims is None else claims
        self.refresh_growth_rate = refresh_growth_rate
        self.refresh_every_n = refresh_every_n
        self.max_reference_episodes = max_reference_episodes
        self.reference = None
        self.n_refreshes = 0
        self._parts: list[EpisodeBatch] = []
        self._n_at_refresh = 0
        self._center = np.zeros(0)
        self._index = FingerprintIndex()
        self._spike_rates: list[float] = []
        self._verdicts: dict[str, int] = {"PASS": 0, "WARN": 0, "FAIL": 0}

    @property
    def n_episodes(self) -> int:
        """Episodes scored so far."""
        return sum(part.n_episodes for part in self._parts)

    def _refresh_due(self, n_new: int) -> bool:
        if self.reference is None:
            return True
        n_since = self.n_episodes + n_new - self._n_at_refresh
        growth = math.ceil(self.refresh_growth_rate * self._n_at_refresh)
        return n_since >= max(1, min(self.refresh_every_n, growth))

    def _refresh(self, batch: EpisodeBatch) -> None:
        from calibra_engine.audit import measure_reference
        from calibra_engine.metrics.fingerprint import (
            content_hash,
            dataset_median,
            trajectory_fingerprint,
        )

        so_far = concat_batches(self._parts) if self._parts else None
        combined = batch if so_far is None else concat_batches([so_far, batch])
        basis = combined
        if combined.n_episodes > self.max_reference_episodes:
            picks = np.linspace(0, combined.n_episodes - 1, self.max_reference_episodes)
            basis = combined.select(np.unique(picks.round().astype(np.int64)))
        self.reference = measure_reference(basis)
        self._center = dataset_median(basis.action)
        self._n_at_refresh = combined.n_episodes
        self.n_refreshes += 1
        self._parts = [] if so_far is None else [so_far]
        if so_far is None:
            self._index.rebuild(np.zeros((0, 0)), np.zeros(0, np.uint64))
        else:
            fingerprints = trajectory_fingerprint(
                so_far, scales=self.reference.scales, center=self._center
            )
            self._index.rebuild(fingerprints, content_hash(so_far))

    def score(self, batch: EpisodeBatch) -> list[EpisodeScore]:
        """Score every episode of ``batch`` (new episodes, in order) and add them.

        Raises
        ------
        SchemaError
            The batch's action width differs from the episodes so far.
        """
        from calibra_engine.audit import audit_batch
        from calibra_engine.metrics.fingerprint import content_hash, trajectory_fingerprint

        if self._parts and batch.action.shape[1] != self._parts[0].action.shape[1]:
            concat_batches([self._parts[0], batch])  # raises SchemaError naming both widths
        if self._refresh_due(batch.n_episodes):
            self._refresh(batch)
        report = audit_batch(
            batch, claims=self.claims, reference=self.reference, dataset_metrics=False
        )
        fingerprints = trajectory_fingerprint(
            batch, scales=self.reference.scales, center=self._center
        )
        hashes = content_hash(batch)
        scores = []
        for position, result in enumerate(report.episodes):
            values = {name: float(v[position]) for name, v in report.per_episode.items()}
            result = self._with_prior_duplicates(
                batch, position, result, values, fingerprints[position], int(hashes[position])
            )
            scores.append(EpisodeScore(result, values, f"{int(hashes[position]):016x}"))
        for position in range(batch.n_episodes):
            self._index.add(fingerprints[position], int(hashes[position]))
            self.record(scores[position].result, scores[position].values)
        self._parts.append(batch)
        return scores

    def record(self, result: EpisodeResult, values: dict[str, float]) -> None:
        """Count a verdict and its jerk spike rate in the running summary."""
        self._spike_rates.append(values.get("jerk_spike_rate", math.nan))
        self._verdicts[result.verdict] += 1

    def _episode_action(self, index_position: int) -> tuple[NDArray[np.float32], int]:
        for part in self._parts:
            if index_position < part.n_episodes:
                rows = part.episode_rows(index_position)
                return part.action[rows], int(part.episode_index[index_position])
            index_position -= part.n_episodes
        raise IndexError(index_position)

    def _exact_twin(self, action: NDArray[np.float32], content_hash: int) -> int | None:
        bits = (action + np.float32(0)).view(np.uint32)  # -0.0 == 0.0, as content_hash
        for candidate in self._index.same_hash(content_hash):
            other, episode_index = self._episode_action(candidate)
            if (
                other.shape == action.shape
                and ((other + np.float32(0)).view(np.uint32) == bits).all()
            ):
                return episode_index
        return None

    def _with_prior_duplicates(
        self,
        batch: EpisodeBatch,
        position: int,
        result: EpisodeResult,
        values: dict[str, float],
        fingerprint: NDArray[np.float64],
        content_hash: int,
    ) -> EpisodeResult:
        """Add the duplicate flags against earlier episodes (the audit saw only ``batch``)."""
        if len(self._index) == 0:
            return result
        twin = self._exact_twin(batch.action[batch.episode_rows(position)], content_hash)
        nearest = self._index.nearest(fingerprint)
        typical = self._index.typical_distance
        if math.isfinite(nearest.distance):
            scale = typical if math.isfinite(typical) and typical > 0 else 1.0
            values["novelty"] = nearest.distance / scale
        flag = None
        if twin is not None:
            values["is_exact_duplicate"] = 1.0
            flag = self._flag("is_exact_duplicate", batch, position, 1.0, twin)
        elif nearest.distance <= self._index.near_radius:
            previous = values.get("near_duplicate_distance", math.inf)
            if nearest.distance < previous:
                values["near_duplicate_distance"] = nearest.distance
                _, twin_index = self._episode_action(nearest.position)
                flag = self._flag(
                    "near_duplicate_distance", batch, position, nearest.distance, twin_index
                )
        if flag is None:
            return result
        flags = [f for f in result.flags if f.kind not in _DUPLICATE_KINDS] + [flag]
        flags.sort(key=lambda f: -VERDICT_RANK[f.severity])
        verdict = max((f.severity for f in flags), key=VERDICT_RANK.__getitem__)
        return replace(result, verdict=verdict, flags=tuple(flags))

    def _flag(
        self, metric: str, batch: EpisodeBatch, position: int, value: float, twin: int
    ) -> Flag | None:
        claim = self.claims.for_metric(metric)
        check = next((c for c in self.claims.checks if c.metric == metric), None)
        if claim is not None and not claim.exceeds(value):
            return None
        item = claim if claim is not None else check
        if item is None:
            return None
        threshold = claim.threshold if claim is not None else 0.0
        kind = "exact_duplicate" if metric == "is_exact_duplicate" else "near_duplicate"
        length = int(batch.lengths[position])
        return Flag(
            kind=kind,
            episode_index=int(batch.episode_index[position]),
            severity=item.severity,
            value=float(value),
            threshold=threshold,
            claim=item.id,
            message=fill_advice(
                item.advice, value=value, threshold=threshold, duplicate_of=twin, length=length
            ),
        )

    def summary(self, *, n_resamples: int = 1000, rng: int = 0) -> WatchSummary:
        """Verdict counts and the mean jerk spike rate so far with a 95% bootstrap CI."""
        from calibra_engine.stats import bootstrap_mean_ci

        rates = np.asarray(self._spike_rates, dtype=np.float64)
        mean, interval = math.nan, (math.nan, math.nan)
        if np.isfinite(rates).any():
            ci = bootstrap_mean_ci(rates, n_resamples=n_resamples, rng=rng)
            mean, interval = float(ci.estimate), (float(ci.low), float(ci.high))
        return WatchSummary(len(self._spike_rates), dict(self._verdicts), mean, interval)
