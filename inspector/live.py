"""Live mode (``calibra inspect --watch DIR``): episodes appear in the views as they are saved.

Two background threads and one lock:

- the **watch thread** runs :meth:`calibra_engine.watch.Watcher.episodes` and appends each
  scored episode (its one-episode batch, result, metric values, operator line) to a
  :class:`~inspector.live_state.LiveDataset` — scoring is never blocked by drawing;
- the **render thread** wakes when episodes arrived, takes one snapshot of the dataset so far
  (one embedding recompute however many arrived — the initial scan of a full directory is a
  single render) and, under the lock shared with the panel callbacks, logs to Rerun with
  :class:`LiveView` and updates the panel (``on_update``).

Per render :class:`LiveView` sends one ``send_columns`` per new-episode trace series (the
newest episode only; older ones are logged when picked in the panel), one verdict-log call
for the others that arrived, the static overview and embedding (whole, one call each) and the
blueprint pointing the trace views at the newest episode. Nothing is logged per step.

:meth:`LiveFeed.stop` (Ctrl-C, server close) sets the stop event, wakes the watcher and
joins both threads.
"""

from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np
import rerun as rr

from calibra_engine.errors import CalibraError
from calibra_engine.watch import ScoredEpisode, Watcher
from inspector import streams
from inspector.classes import SELECTION_CLASSES, VERDICT_CLASS_IDS, VERDICT_CLASSES
from inspector.live_state import LiveDataset, LiveSnapshot
from inspector.session import DatasetSession
from inspector.traces import trace_groups
from layouts.inspector import inspector_blueprint

__all__ = ["LiveFeed", "LiveView", "live_session", "live_summary_markdown", "start_live"]

UpdateFn = Callable[[LiveSnapshot, dict[str, str]], None]
LIVE_PLANNER_NOTE = "live mode: no coreset while recording (open the finished dataset to plan one)"


class LiveView:
    """The Rerun side of live mode: one recording that gains episodes.

    Parameters
    ----------
    rec : rerun.RecordingStream
        With its sink already set (served viewer, file or memory).
    root : str
        The watched directory (named in the waiting note).
    """

    def __init__(self, rec: rr.RecordingStream, *, root: str) -> None:
        self.rec, self.root = rec, root

    def start(self) -> None:
        """Annotations (embedding classes = verdicts), a waiting note and the first blueprint."""
        streams.log_annotations(self.rec)
        self.rec.log(
            "embedding", rr.AnnotationContext(SELECTION_CLASSES + VERDICT_CLASSES), static=True
        )
        streams.log_notes(
            self.rec, {"episode": f"Live mode: waiting for the first episode in {self.root}."}
        )
        self.rec.send_blueprint(inspector_blueprint(episode_index=None, has_3d=True))

    def show(self, snapshot: LiveSnapshot) -> dict[str, str]:
        """Log the episodes of ``snapshot.new_positions`` and show the newest one.

        Returns
        -------
        dict of str to str
            Notes of the newest episode's views (as :func:`inspector.streams.log_episode`).
        """
        rec, report = self.rec, snapshot.report
        new = snapshot.new_positions
        if new.size > 1:
            streams.log_verdict_log(rec, report, positions=new[:-1])
        newest = int(new[-1])
        notes = streams.append_episode(rec, snapshot.batch, report, newest)
        streams.log_overview(rec, report)
        if np.isfinite(snapshot.pca_2d).all(axis=1).any():
            class_ids = VERDICT_CLASS_IDS[
                np.searchsorted(["FAIL", "PASS", "WARN"], report.verdicts)
            ]
            notes.update(
                streams.log_embedding(rec, report, snapshot.pca_2d, snapshot.pca_3d, class_ids)
            )
        else:
            notes["embedding"] = "No PCA embedding yet: no episode has finite features."
        streams.log_notes(rec, notes)
        episode_index = report.episodes[newest].episode_index
        rec.send_blueprint(
            inspector_blueprint(
                episode_index=episode_index,
                has_3d=True,
                notes=notes,
                groups=trace_groups(snapshot.batch),
                n_steps=int(snapshot.batch.lengths[newest]),
                fps_hz=snapshot.batch.fps_hz,
            )
        )
        return notes


class LiveFeed:
    """Watcher → dataset so far → :class:`LiveView` (+ ``on_update``), on background threads.

    Parameters
    ----------
    watcher : Watcher
        Not started yet; its scorer is swapped for one that hands on each episode's batch.
    view : LiveView
    lock : threading.RLock, optional
        Held while logging and updating the panel (share the panel callbacks' lock).
    on_update : callable(snapshot, notes), optional
        Called under ``lock`` after each render (the panel's live counter).
    on_message : callable(str), optional
        Watcher notes (corrupt files, mode) and live-mode errors.
    """

    def __init__(
        self,
        watcher: Watcher,
        view: LiveView,
        *,
        lock: threading.RLock | None = None,
        on_update: UpdateFn | None = None,
        on_message: Callable[[str], None] | None = None,
    ) -> None:
        self.watcher, self.view = watcher, view
        self.lock = lock or threading.RLock()
        self.on_update = on_update
        self.on_message = on_message or (lambda text: None)
        self.dataset = LiveDataset(str(watcher.root))
        self.error: BaseException | None = None
        self.n_rendered = 0
        self._stop = threading.Event()
        self._dirty = threading.Event()
        self._rendered = threading.Condition()
        self._threads: list[threading.Thread] = []
        watcher.on_episode(self.handle)
        watcher.on_message(self.on_message)

    # -- called in the watch thread ------------------------------------------------------------
    def handle(self, scored: ScoredEpisode) -> None:
        """Append one scored episode to the dataset so far and wake the renderer."""
        batch = scored.batch
        if batch is None:
            self.on_message(f"live mode: no data for episode {scored.episode_index}; not shown")
            return
        self.dataset.append(batch, scored.result, scored.values, scored.line)
        self._dirty.set()

    # -- called in the render thread (or by tests, synchronously) -------------------------------
    def render_pending(self) -> LiveSnapshot | None:
        """Log every episode that arrived since the last render; None when there was none."""
        snapshot = self.dataset.snapshot()
        if snapshot is None:
            return None
        with self.lock:
            notes = self.view.show(snapshot)
            if self.on_update is not None:
                self.on_update(snapshot, notes)
        with self._rendered:
            self.n_rendered = snapshot.n_episodes
            self._rendered.notify_all()
        return snapshot

    def wait_for(self, n_episodes: int, *, timeout_s: float) -> bool:
        """Block until ``n_episodes`` are rendered (True) or ``timeout_s`` passed or it failed."""
        with self._rendered:
            return self._rendered.wait_for(
                lambda: self.n_rendered >= n_episodes or self.error is not None, timeout=timeout_s
            ) and (self.error is None)

    # -- threads -----------------------------------------------------------------------------
    def start(self) -> None:
        """Log the waiting view, then start the watch and render threads."""
        with self.lock:
            self.view.start()
        for name, target in (("watch", self._watch), ("render", self._render_loop)):
            thread = threading.Thread(target=target, name=f"calibra-live-{name}", daemon=True)
            self._threads.append(thread)
            thread.start()

    def _fail(self, err: BaseException) -> None:
        self.error = err
        if isinstance(err, CalibraError):
            self.on_message(f"live mode stopped: {err}")
        else:  # a bug: keep the traceback, stop live mode, keep the server alive
            traceback.print_exception(err, file=sys.stderr)
            self.on_message("live mode stopped: internal error (traceback on the terminal)")
        with self._rendered:
            self._rendered.notify_all()

    def _watch(self) -> None:
        try:
            for _ in self.watcher.episodes(stop=self._stop):
                pass
        except Exception as err:  # reported (_fail), never swallowed
            self._fail(err)
        finally:
            self._dirty.set()

    def _render_loop(self) -> None:
        while True:
            self._dirty.wait(timeout=0.5)
            self._dirty.clear()
            try:
                self.render_pending()
            except Exception as err:  # reported (_fail), never swallowed
                self._fail(err)
                return
            if self._stop.is_set() or not self._threads[0].is_alive():
                return

    def stop(self, *, timeout_s: float = 5.0) -> None:
        """Stop watching, finish the last render, join the threads and close the watcher."""
        self._stop.set()
        self.watcher.feed.wake.set()  # the watch loop sleeps on it between passes
        self._dirty.set()
        for thread in self._threads:
            thread.join(timeout=timeout_s)
        self.watcher.close()

    @property
    def is_running(self) -> bool:
        """Both threads are alive."""
        return bool(self._threads) and all(t.is_alive() for t in self._threads)


def live_summary_markdown(root: str, snapshot: LiveSnapshot) -> str:
    """The panel's live counter: episodes so far, PASS/WARN/FAIL, the newest verdict."""
    counts = snapshot.report.verdict_counts()
    newest = snapshot.report.episodes[int(snapshot.new_positions[-1])]
    return (
        f"**Live** · watching `{root}`\n\n"
        f"**{snapshot.n_episodes} episodes** · PASS {counts['PASS']} · WARN {counts['WARN']} · "
        f"FAIL {counts['FAIL']}\n\n"
        f"Newest: episode {newest.episode_index} **{newest.verdict}**"
    )


def live_session(snapshot: LiveSnapshot, root: str) -> DatasetSession:
    """A panel session for the dataset so far (no coreset plan; the live embedding)."""
    return DatasetSession(
        path=root,
        batch=snapshot.batch,
        report=snapshot.report,
        planner=None,
        planner_error=LIVE_PLANNER_NOTE,
        live_embedding=(snapshot.pca_2d, snapshot.pca_3d),
    )


def start_live(inspector: Any, watcher: Watcher) -> LiveFeed:
    """Bind a fresh recording of ``inspector`` to ``watcher`` and start live mode.

    Parameters
    ----------
    inspector : inspector.controller.Inspector
    watcher : Watcher
        Not started yet.
    """
    root = str(watcher.root)
    rec = inspector.begin_live(root)

    def on_update(snapshot: LiveSnapshot, notes: dict[str, str]) -> None:
        newest = int(snapshot.new_positions[-1])
        inspector.show_live(
            live_session(snapshot, root),
            newest,
            notes,
            summary=live_summary_markdown(root, snapshot),
            status=snapshot.lines[newest],
        )

    feed = LiveFeed(
        watcher, LiveView(rec, root=root), lock=inspector.lock, on_update=on_update,
        on_message=inspector.note,
    )  # fmt: skip
    feed.start()
    return feed
