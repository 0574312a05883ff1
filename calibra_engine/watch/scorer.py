"""Incremental scoring: each new episode against the reference of the dataset recorded so far.

:class:`IncrementalScorer` keeps the episodes so far (one concatenated ``EpisodeBatch`` plus
the batches added since), an :class:`~calibra_engine.audit.AuditReference` measured on them,
and a :class:`~calibra_engine.watch.neighbors.FingerprintIndex`. A new batch (usually one
episode) goes through the audit core that the full audit uses: the per-episode metric
table against the reference (``compute_episode_metrics``), then flags, duplicate flags and
verdicts (:func:`calibra_engine.audit.scoring.score_episodes`) — never dataset-level
metrics on a single episode. Duplicates link a new episode to its exact twin or nearest
*earlier* episode from the index with the audit's rule and radius
(:mod:`calibra_engine.audit.duplicates`); the group keeps the member that arrived first,
whose verdict is already out.

Reference refresh: when the dataset grew by ``refresh_growth_rate`` (25%) since the last
refresh or ``refresh_every_n`` (20) episodes arrived, whichever comes first, the reference
is re-measured on the dataset so far including the new batch (on an evenly spaced subset of
at most ``max_reference_episodes`` episodes, which bounds the refresh cost at ~0.7 s for
300-step episodes). The length fence alone is re-measured for every new episode, over the
lengths of every episode so far and the new one (the full audit's fence includes the episode
it judges too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibra_engine.audit.duplicates import DuplicateAssignment, near_radius
from calibra_engine.audit.reference import AuditReference, with_length_fence
from calibra_engine.batch import EpisodeBatch, concat_batches
from calibra_engine.claims import ClaimSet, load_claims
from calibra_engine.reports import EpisodeResult
from calibra_engine.watch.neighbors import FingerprintIndex

__all__ = ["EpisodeScore", "IncrementalScorer", "WatchSummary"]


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


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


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
    reference : AuditReference or None, default=None
        Score every episode against this fixed reference (never refreshed), e.g. the one
        of a whole dataset to compare watch with the full audit; None measures the
        dataset so far.
    """

    def __init__(
        self,
        *,
        claims: ClaimSet | None = None,
        refresh_growth_rate: float = 0.25,
        refresh_every_n: int = 20,
        max_reference_episodes: int = 2000,
        reference: AuditReference | None = None,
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
        self._index = FingerprintIndex(near_radius=near_radius(self.claims))
        self._fixed_reference = reference
        self._kept: list[int] = []  # index position -> its group's kept member
        self._root: list[int] = []  # index position -> earliest bit-identical episode
        self._episode_index: list[int] = []
        self._spike_rates: list[float] = []
        self._sources: list[str] = []  # index position -> its file ("" when unknown)
        self._verdicts: dict[str, int] = {"PASS": 0, "WARN": 0, "FAIL": 0}

    @property
    def n_episodes(self) -> int:
        """Episodes scored so far."""
        return sum(part.n_episodes for part in self._parts)

    def _refresh_due(self, n_new: int) -> bool:
        if self.reference is None:
            return True
        if self._fixed_reference is not None:
            return False
        n_since = self.n_episodes + n_new - self._n_at_refresh
        growth = math.ceil(self.refresh_growth_rate * self._n_at_refresh)
        return n_since >= max(1, min(self.refresh_every_n, growth))

    def _refresh(self, batch: EpisodeBatch) -> None:
        from calibra_engine.audit import measure_reference
        from calibra_engine.metrics.fingerprint import dataset_median, trajectory_fingerprint
        from calibra_engine.metrics.twins import content_hash

        so_far = concat_batches(self._parts) if self._parts else None
        combined = batch if so_far is None else concat_batches([so_far, batch])
        basis = combined
        if combined.n_episodes > self.max_reference_episodes:
            picks = np.linspace(0, combined.n_episodes - 1, self.max_reference_episodes)
            basis = combined.select(np.unique(picks.round().astype(np.int64)))
        fixed = self._fixed_reference
        self.reference = measure_reference(basis) if fixed is None else fixed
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

    def score(self, batch: EpisodeBatch, *, sources: list[str] | None = None) -> list[EpisodeScore]:
        """Score every episode of ``batch`` (new episodes, in order) and add them.

        ``sources`` names where each episode came from (a file, relative to the watched
        directory); a duplicate message names the earlier twin's file whenever its episode
        number alone is ambiguous (a copied file keeps its internal episode number).

        Raises
        ------
        SchemaError
            The batch's action width differs from the episodes so far.
        """
        from calibra_engine.audit.duplicates import N_FINGERPRINT_POINTS, novelty
        from calibra_engine.audit.episode_metrics import compute_episode_metrics
        from calibra_engine.audit.scoring import score_episodes
        from calibra_engine.claims.evidence import claim_confidences
        from calibra_engine.metrics.fingerprint import trajectory_fingerprint
        from calibra_engine.metrics.twins import content_hash

        if self._parts and batch.action.shape[1] != self._parts[0].action.shape[1]:
            concat_batches([self._parts[0], batch])  # raises SchemaError naming both widths
        if self._refresh_due(batch.n_episodes):
            self._refresh(batch)
        reference = self._with_length_fence(batch)
        metrics = compute_episode_metrics(batch, reference=reference, claims=self.claims)
        fingerprints = trajectory_fingerprint(
            batch, n_points=N_FINGERPRINT_POINTS, scales=self.reference.scales, center=self._center
        )
        hashes = content_hash(batch)
        self._parts.append(batch)  # before the search: copies within the batch count too
        first = len(self._sources)
        self._sources += list(sources) if sources is not None else [""] * batch.n_episodes
        nearest, assignment = self._assign_duplicates(batch, fingerprints, hashes)
        metrics.values["novelty"] = novelty(nearest, typical=self._index.typical_distance)
        scored = score_episodes(
            batch,
            metrics,
            self.claims,
            assign=lambda _rank: assignment,  # earlier episodes keep their verdicts
            confidences=claim_confidences(self.claims),
        )
        scores = []
        for position, result in enumerate(scored.episodes):
            result = self._name_ambiguous_twin(result, first + position)
            values = {name: float(v[position]) for name, v in scored.values.items()}
            scores.append(EpisodeScore(result, values, f"{int(hashes[position]):016x}"))
            self.record(result, values)
        return scores

    def _with_length_fence(self, batch: EpisodeBatch) -> AuditReference:
        """The reference with its length fences over every episode so far and ``batch``.

        The full audit judges an episode's length against a fence measured on the whole
        dataset, the episode included; watch does the same with the dataset so far (lengths
        are all it needs, so this costs nothing between reference refreshes). Measured on
        the earlier episodes alone, the fence of a few tightly clustered first episodes
        calls the next ordinary one "much shorter than the others": Piper's first five are
        274-314 steps, fence 295, and its 6th (257 steps) FAILed ``truncated`` in watch and
        PASSes in the full audit (fence 240.6 with it, 134 over all 55). A fixed reference
        (``reference=``) is used as given.
        """
        if self._fixed_reference is not None:
            return self.reference
        parts = [*self._parts, batch]
        lengths = np.concatenate([part.lengths for part in parts])
        tasks = None
        if all(part.task_index is not None for part in parts):
            tasks = np.concatenate([part.task_index for part in parts])
        return with_length_fence(self.reference, lengths, tasks)

    def record(self, result: EpisodeResult, values: dict[str, float]) -> None:
        """Count a verdict and its jerk spike rate in the running summary."""
        self._spike_rates.append(values.get("jerk_spike_rate", math.nan))
        self._verdicts[result.verdict] += 1

    def _episode_action(self, index_position: int) -> NDArray[np.float32]:
        for part in self._parts:
            if index_position < part.n_episodes:
                return part.action[part.episode_rows(index_position)]
            index_position -= part.n_episodes
        raise IndexError(index_position)

    def twin_name(self, index_position: int, episode_index: int) -> str:
        """How a duplicate message names the earlier episode at ``index_position``.

        Its episode number, plus its file when the number alone is ambiguous: the new
        episode (``episode_index``) has the same number, or several earlier episodes do.
        """
        number = self._episode_index[index_position]
        ambiguous = number == episode_index or self._episode_index.count(number) > 1
        if not ambiguous:
            return str(number)
        source = self._sources[index_position]
        where = source or f"the {_ordinal(index_position + 1)} episode scored"
        return f"{number} ({where})"

    def _name_ambiguous_twin(self, result: EpisodeResult, index_position: int) -> EpisodeResult:
        """Duplicate messages of the episode at ``index_position`` name its kept twin's file
        when the twin's episode number alone is ambiguous (``ep 3 ... copy of episode 3``)."""
        kept = self._kept[index_position]
        if kept == index_position:
            return result
        number = self._episode_index[kept]
        name = self.twin_name(kept, self._episode_index[index_position])
        if name == str(number):
            return result
        flags = tuple(
            replace(f, message=f.message.replace(f"episode {number}", f"episode {name}", 1))
            if f.kind in ("near_duplicate", "exact_duplicate")
            else f
            for f in result.flags
        )
        return replace(result, flags=flags)

    def _exact_twin(self, action: NDArray[np.float32], content_hash: int) -> int | None:
        """Index position of the earliest bit-identical earlier episode, or None."""
        bits = (action + np.float32(0)).view(np.uint32)  # -0.0 == 0.0, as content_hash
        for candidate in self._index.same_hash(content_hash):
            other = self._episode_action(candidate)
            if (
                other.shape == action.shape
                and ((other + np.float32(0)).view(np.uint32) == bits).all()
            ):
                return candidate
        return None

    def _assign_duplicates(
        self, batch: EpisodeBatch, fingerprints: NDArray[np.float64], hashes: NDArray[np.uint64]
    ) -> tuple[NDArray[np.float64], DuplicateAssignment]:
        """Link each new episode to the group of its exact twin or nearest earlier episode.

        The link rule and radius are the audit's (:mod:`calibra_engine.audit.duplicates`);
        an earlier episode's verdict is already out, so a group keeps the member that
        arrived first. Each new episode joins the index before the next one is searched.
        """
        radius = self._index.near_radius
        nearest = np.full(batch.n_episodes, np.nan)
        kept_index = np.full(batch.n_episodes, -1, np.int64)
        is_exact = np.zeros(batch.n_episodes, bool)
        link_distance = np.full(batch.n_episodes, np.inf)
        for position in range(batch.n_episodes):  # new episodes only: usually one
            found = self._index.nearest(fingerprints[position])
            twin = None
            if len(self._index):
                action = batch.action[batch.episode_rows(position)]
                twin = self._exact_twin(action, int(hashes[position]))
            nearest[position] = found.distance
            linked = twin if twin is not None else found.position
            me = self._index.add(fingerprints[position], int(hashes[position]))
            self._episode_index.append(int(batch.episode_index[position]))
            if twin is None and not found.distance < radius:
                self._kept.append(me)
                self._root.append(me)
                continue
            kept = self._kept[linked]
            self._kept.append(kept)
            self._root.append(me if twin is None else self._root[twin])
            kept_index[position] = self._episode_index[kept]
            is_exact[position] = twin is not None and self._root[twin] == self._root[kept]
            link_distance[position] = 0.0 if twin is not None else found.distance
        return nearest, DuplicateAssignment(kept_index, is_exact, link_distance)

    def summary(self, *, n_resamples: int = 1000, rng: int = 0) -> WatchSummary:
        """Verdict counts and the mean jerk spike rate so far with a 95% bootstrap CI."""
        from calibra_engine.stats import bootstrap_mean_ci

        rates = np.asarray(self._spike_rates, dtype=np.float64)
        mean, interval = math.nan, (math.nan, math.nan)
        if np.isfinite(rates).any():
            ci = bootstrap_mean_ci(rates, n_resamples=n_resamples, rng=rng)
            mean, interval = float(ci.estimate), (float(ci.low), float(ci.high))
        return WatchSummary(len(self._spike_rates), dict(self._verdicts), mean, interval)
