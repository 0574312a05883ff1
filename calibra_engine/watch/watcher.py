"""The Watcher: discover complete episodes, score each once, report, log and notify subscribers."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calibra_engine.batch import EpisodeBatch
from calibra_engine.claims import ClaimSet
from calibra_engine.errors import CalibraError, DatasetError
from calibra_engine.formats.detect import check_control, with_control
from calibra_engine.reports import EpisodeResult
from calibra_engine.watch.advice import operator_line
from calibra_engine.watch.completeness import FileGate
from calibra_engine.watch.episode_source import EpisodeRead
from calibra_engine.watch.log import EpisodeLog
from calibra_engine.watch.observer import ChangeFeed, start_observer
from calibra_engine.watch.scorer import IncrementalScorer, WatchSummary
from calibra_engine.watch.sources import detect_layout, make_source

__all__ = ["ScoredEpisode", "WatchOptions", "Watcher"]


@dataclass(frozen=True)
class WatchOptions:
    """Timing and refresh options of :class:`Watcher` (seconds unless named otherwise)."""

    debounce_s: float = 0.3
    corrupt_after_s: float = 2.0
    poll: bool = False
    poll_interval_s: float = 1.0
    tick_s: float = 0.05
    refresh_growth_rate: float = 0.25
    refresh_every_n: int = 20


@dataclass(frozen=True)
class ScoredEpisode:
    """One scored episode as the operator, the log and the inspector see it.

    ``saved_at_s`` / ``scored_at_s`` are wall-clock seconds since the epoch (file mtime and
    the moment the verdict was ready); ``line`` is the operator line; ``batch`` the episode's
    own arrays (one episode), for live views.
    """

    source: str
    episode_index: int
    result: EpisodeResult
    values: dict[str, float]
    content_hash: str
    line: str
    saved_at_s: float
    scored_at_s: float
    policy: str | None = None
    batch: EpisodeBatch | None = field(default=None, repr=False, compare=False)

    @property
    def verdict(self) -> str:
        """PASS, WARN or FAIL."""
        return self.result.verdict

    def to_record(self) -> dict[str, Any]:
        """The JSON log record (docs/watch.md)."""
        from calibra_engine.reports.report import _number

        return {
            "source": self.source,
            "episode_index": self.episode_index,
            "content_hash": self.content_hash,
            "verdict": self.verdict,
            "line": self.line,
            "length": self.result.length,
            "flags": [f.to_dict() for f in self.result.flags],
            "metrics": {k: _number(v) for k, v in sorted(self.values.items())},
            "saved_at_s": self.saved_at_s,
            "scored_at_s": self.scored_at_s,
            "policy": self.policy,
        }


class Watcher:
    """Watch a recording directory and score every episode once, as soon as it is complete.

    Parameters
    ----------
    root : path-like
        Directory being recorded into (LeRobot root, or a folder of HDF5 / MCAP files).
    format : {"auto", "lerobot", "hdf5", "mcap"}, default="auto"
        ``auto`` waits until the directory shows which format it holds.
    action_key, state_key : str, optional
        Column overrides passed to the adapters.
    control : {"position", "delta", "velocity"} or None, default=None
        What the actions command, overriding what the files declare (as ``--control``).
    log : path-like, optional
        JSONL log (see :class:`~calibra_engine.watch.log.EpisodeLog`).
    policy : str, optional
        Target policy family; recorded in each log record (the predictor is not used yet).
    options : WatchOptions, optional
    claims : ClaimSet, optional
    clock : callable returning seconds, default=time.monotonic
        Debounce clock (injected in tests).

    Raises
    ------
    DatasetError
        ``root`` does not exist or is not a directory.
    """

    def __init__(
        self,
        root: str | Path,
        *,
        format: str = "auto",
        action_key: str | None = None,
        state_key: str | None = None,
        control: str | None = None,
        log: str | Path | None = None,
        policy: str | None = None,
        options: WatchOptions | None = None,
        claims: ClaimSet | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            found = "a file" if self.root.exists() else "nothing"
            raise DatasetError(
                f"expected a directory to watch at {self.root}; found {found}", path=self.root
            )
        detect_layout(self.root, format)  # validates format
        check_control(control)
        self.control = control
        self.format, self.policy = format, policy
        self.options = options or WatchOptions()
        self._keys = {"action_key": action_key, "state_key": state_key}
        self._episode_callbacks: list[Callable[[ScoredEpisode], None]] = []
        self._message_callbacks: list[Callable[[str], None]] = []
        self.gate = FileGate(
            self.root,
            debounce_s=self.options.debounce_s,
            corrupt_after_s=self.options.corrupt_after_s,
            clock=clock,
            report=self._message,
        )
        self.scorer = IncrementalScorer(
            claims=claims,
            refresh_growth_rate=self.options.refresh_growth_rate,
            refresh_every_n=self.options.refresh_every_n,
        )
        self.log = None if log is None else EpisodeLog(log)
        self.layout: str | None = None
        self._source = None
        self._seen_indices: set[int] = set()
        self.feed = ChangeFeed()
        self.mode = "not started"

    # -- subscriptions ---------------------------------------------------------------------
    def on_episode(self, callback: Callable[[ScoredEpisode], None]) -> None:
        """Call ``callback(scored)`` for every newly scored episode (in the watch thread)."""
        self._episode_callbacks.append(callback)

    def on_message(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(text)`` for notes: corrupt/unreadable files, mode, skipped episodes."""
        self._message_callbacks.append(callback)

    def _message(self, text: str) -> None:
        for callback in self._message_callbacks:
            callback(text)

    def summary(self) -> WatchSummary:
        """Episodes so far, PASS/WARN/FAIL counts, jerk spike rate so far with its 95% CI."""
        return self.scorer.summary()

    # -- one pass ---------------------------------------------------------------------------
    def step(self, progress: Callable[[int, int], None] | None = None) -> list[ScoredEpisode]:
        """Read and score every episode that became complete; returns the new ones."""
        for path in self.feed.drain_closed():
            self.gate.mark_closed(path)
        if self._source is None:
            self.layout = detect_layout(self.root, self.format)
            if self.layout is None:
                return []
            self._source = make_source(self.root, self.layout, self.gate, **self._keys)
        scored = []
        for read in self._source.poll(progress):
            episode = self._score(read)
            if episode is not None:
                scored.append(episode)
        return scored

    def _label(self, read: EpisodeRead, *, repeated: bool) -> str:
        """``ep 12``; with the file name unless the layout's numbers are unique (LeRobot)."""
        index = int(read.batch.episode_index[0])
        if self.layout == "lerobot" and not repeated:
            return f"ep {index}"
        return f"ep {index} ({Path(read.source).name})"

    def _score(self, read: EpisodeRead) -> ScoredEpisode | None:
        index = int(read.batch.episode_index[0])
        repeated = index in self._seen_indices  # e.g. a copied file keeps its episode number
        try:
            batch = with_control(read.batch, self.control)
            score = self.scorer.score(batch, sources=[read.source])[0]
        except CalibraError as err:
            self._message(f"skipped {read.source} (episode {index}): {err}")
            return None
        if self.log is not None and (read.source, index, score.content_hash) in self.log:
            return None  # logged before a restart: part of the dataset so far, not reported again
        self._seen_indices.add(index)
        line = operator_line(
            self._label(read, repeated=repeated),
            score.result,
            score.values,
            timestamp_s=read.batch.timestamp_s,
            dt_s=self.scorer.reference.scales.nominal_dt_s,
        )
        episode = ScoredEpisode(
            read.source,
            index,
            score.result,
            score.values,
            score.content_hash,
            line,
            read.saved_at_s,
            time.time(),
            self.policy,
            batch,
        )
        if self.log is not None:
            self.log.append(episode.to_record())
        for callback in self._episode_callbacks:
            callback(episode)
        return episode

    # -- the loop ---------------------------------------------------------------------------
    def episodes(
        self,
        *,
        stop: threading.Event | None = None,
        once: bool = False,
        progress: Callable[[int, int], None] | None = None,
    ) -> Iterator[ScoredEpisode]:
        """Scored episodes as they arrive: first those already on disk, then new ones.

        Parameters
        ----------
        stop : threading.Event, optional
            Set it (from any thread) to end the iteration.
        once : bool, default=False
            Score what is on disk now and return (no observer).
        progress : callable(n_files_done, n_files), optional
            Called during the initial scan.
        """
        stop = stop or threading.Event()
        observer = None
        if not once:
            ignore = () if self.log is None else (self.log.path,)
            observer, self.mode = start_observer(
                self.root,
                self.feed,
                poll=self.options.poll,
                poll_interval_s=self.options.poll_interval_s,
                ignore=ignore,
            )
            self._message(f"watching {self.root} ({self.mode})")
        try:
            yield from self.step(progress)
            deadline = time.monotonic() + self.options.debounce_s + self.options.corrupt_after_s
            while not stop.is_set():
                if once and (self.gate.n_pending == 0 or time.monotonic() > deadline + 0.5):
                    return
                idle_s = max(self.options.poll_interval_s, 1.0)
                self.feed.wake.wait(self.options.tick_s if self.gate.n_pending else idle_s)
                self.feed.wake.clear()
                yield from self.step()
        finally:
            if observer is not None:
                observer.stop()
                observer.join(timeout=2.0)

    def run(self, *, stop: threading.Event | None = None, once: bool = False) -> None:
        """Watch until ``stop`` is set (or, with ``once``, until what is on disk is scored)."""
        for _ in self.episodes(stop=stop, once=once):
            pass

    def close(self) -> None:
        """Close the log."""
        if self.log is not None:
            self.log.close()
