"""The inspector's panel state: panel callbacks → session changes → draws and panel text.

Long work (open, re-audit, re-plan, exports, prediction) runs on the job runner
(:mod:`inspector.jobs`) and shows progress in the panel, so callbacks return at once and the
panel never freezes. A retention change runs inline: it re-sends the embedding's class ids
only. What is logged to Rerun and the viser scene is in :mod:`inspector.draw`.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import numpy as np
import rerun as rr
import viser

from calibra_engine.errors import CalibraError
from inspector import draw, exports
from inspector.jobs import JobRunner
from inspector.marks_state import MarksStore
from inspector.panel import COLOUR_BY_FIXED, build_panel, selection_text, summary_markdown
from inspector.prediction import prediction_markdown
from inspector.recent import RecentDatasets
from inspector.scene import EmbeddingCloud, scene_points
from inspector.session import DatasetSession, Planner, open_session
from inspector.table import EpisodeTable
from inspector.table_panel import TablePanel
from inspector.views_panel import ViewsPanel

__all__ = ["Inspector"]


class Inspector:
    """A viser panel bound to a Rerun recording factory.

    Parameters
    ----------
    server : viser.ViserServer
    make_recording : callable returning rerun.RecordingStream
        Called once per opened dataset; the stream must already have its sink (served
        viewer, file or memory).
    planner : Planner or None
        ``plan_coreset`` or a stand-in.
    viewer_url : str or None
        The Rerun web viewer the panel links to.
    recent : RecentDatasets or None
    export_dir : str, default="."
        Where export paths point by default.
    load_options : mapping, optional
        ``format``, ``action_key``, ``state_key``, ``control`` for loading.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        make_recording: Callable[[], rr.RecordingStream],
        planner: Planner | None,
        viewer_url: str | None = None,
        recent: RecentDatasets | None = None,
        export_dir: str = ".",
        initial_path: str = "",
        load_options: dict[str, Any] | None = None,
    ) -> None:
        self.server = server
        self.make_recording = make_recording
        self.planner = planner
        self.recent = recent or RecentDatasets()
        self.load_options = dict(load_options or {})
        self.panel = build_panel(
            server, path=initial_path, recent=self.recent.load(), viewer_url=viewer_url,
            export_dir=export_dir,
        )  # fmt: skip
        self.cloud = EmbeddingCloud(server)
        self.table: EpisodeTable | None = None
        self.table_panel = TablePanel(
            server, on_choose=lambda position: self._guard(self.show_episode, position),
            on_mark=lambda mark: self._guard(self.mark_shown, mark),
            order=self.panel.gui_episode_folder.order + 0.5,
        )  # fmt: skip
        self.marks_store: MarksStore | None = None
        self.views_panel = ViewsPanel(
            server, on_groups=lambda: self._guard(self.show_episode, self.episode_position),
            order=self.panel.gui_episode_folder.order + 0.25,
        )  # fmt: skip
        self.session: DatasetSession | None = None
        self.rec: rr.RecordingStream | None = None
        self.episode_position = 0
        self._notes: dict[int, dict[str, str]] = {}
        self.videos = None  # draw.EpisodeVideos of the current recording
        self._embedding_notes: dict[str, str] = {}
        self._lock = threading.RLock()
        self._syncing = False
        self.jobs = JobRunner(self.panel, on_error=self._error)
        self._wire()

    def _wire(self) -> None:
        p = self.panel
        p.gui_open.on_click(lambda _: self.open(p.gui_path.value))
        p.gui_rerun_audit.on_click(lambda _: self.reaudit())
        p.gui_recent.on_update(lambda _: self._on_recent())
        p.gui_retention.on_update(
            lambda _: self._guard(self.set_retention_percent, p.gui_retention.value)
        )
        p.gui_keep.on_update(lambda _: self._guard(self.set_keep_text, p.gui_keep.value))
        p.gui_strategy.on_update(lambda _: self.set_strategy(p.gui_strategy.value))
        p.gui_colour_by.on_update(lambda _: self._guard(self.apply_colours))
        p.gui_episode.on_update(lambda _: self._guard(self.show_episode_index, p.gui_episode.value))
        p.gui_policy.on_update(lambda _: self.update_prediction())
        p.gui_export_coreset.on_click(lambda _: self.export_coreset(p.gui_export_path.value))
        p.gui_export_dataset.on_click(lambda _: self.export_dataset(p.gui_export_dir.value))
        self.server.scene.on_click()(self._on_scene_click)  # fmt: skip

    def _guard(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run a quick callback under the lock; skip echoes of our own handle updates."""
        with self._lock:
            if self._syncing or self.session is None:
                return
            try:
                fn(*args)
            except CalibraError as err:
                self._error(str(err))

    def _set_quietly(self, handle: Any, value: Any) -> None:
        """Set a handle's value without running our own callback for it."""
        previous, self._syncing = self._syncing, True
        try:
            handle.value = value
        finally:
            self._syncing = previous

    @property
    def lock(self) -> threading.RLock:
        """Serializes Rerun and panel updates (callbacks, the worker, live mode's renderer)."""
        return self._lock

    def note(self, text: str) -> None:
        """Show a note (not an error) in the panel status and on the terminal."""
        self.panel.gui_status.content = f"_{text}_"
        sys.stderr.write(f"calibra inspect: {text}\n")

    def _error(self, message: str) -> None:
        """Show ``message`` in the panel status, as a notification, and on the terminal."""
        self.panel.gui_status.content = f"**Error:** {message}"
        sys.stderr.write(f"calibra inspect: error: {message}\n")
        for client in self.server.get_clients().values():
            client.add_notification("calibra", message, color="red", auto_close_seconds=10.0)

    def _submit(self, label: str, job: Callable[[], None], *, quiet: bool = False) -> Future | None:
        """Run ``job`` on the job runner (progress bar, errors to the panel)."""
        return self.jobs.submit(label, job, quiet=quiet)

    def _on_recent(self) -> None:
        value = self.panel.gui_recent.value
        if self._syncing:
            return
        if value and value != "(none)" and value != self.panel.gui_path.value:
            self.panel.gui_path.value = value
            self.open(value)

    def open(self, path: str) -> Future:
        """Load, audit and plan ``path`` in the background, then log every view."""
        keep_rate = self.panel.gui_retention.value / 100.0
        strategy = self.panel.gui_strategy.value

        def job() -> None:
            started = time.perf_counter()
            self.panel.gui_progress.value = 2.0

            def progress(done: int, total: int) -> None:
                self.panel.gui_progress.value = 2.0 + 60.0 * done / max(total, 1)

            session = open_session(
                path, planner=self.planner, strategy=strategy, keep_rate=keep_rate,
                progress=progress, **self.load_options,
            )  # fmt: skip
            self.panel.gui_progress.value = 85.0
            store = MarksStore(path)
            marks, marks_note = store.load(session.batch.episode_index)
            session.set_marks(marks)
            with self._lock:
                self.marks_store = store
                self._show_session(session)
            previous, self._syncing = self._syncing, True
            try:  # new options may move the dropdown's value: that is not the user picking
                self.panel.gui_recent.options = self.recent.add(path)
                self.panel.gui_path.value = path
            finally:
                self._syncing = previous
            self.panel.gui_status.content = (
                f"Opened `{path}`: {session.n_episodes} episodes in "
                f"{time.perf_counter() - started:.1f} s"
            ) + (f" ({marks_note})" if marks_note else "")

        return self._submit(f"opening {path}", job)

    def reaudit(self) -> Future:
        """Load and audit the current dataset again (plans are recomputed)."""
        return self.open(self.session.path if self.session else self.panel.gui_path.value)

    def _show_session(self, session: DatasetSession) -> None:
        self.session = session
        if self.rec is not None:
            self.rec.flush()
            self.rec.disconnect()
        self.rec = self.make_recording()
        self._notes.clear()
        self.videos = draw.episode_videos(session)
        draw.draw_session(self.rec, session)
        self._log_embedding()
        p = self.panel
        p.gui_summary.content = summary_markdown(session.report)
        metrics = tuple(sorted(session.report.per_episode))
        self._set_quietly(p.gui_colour_by, COLOUR_BY_FIXED[0])
        p.gui_colour_by.options = COLOUR_BY_FIXED + metrics
        indexes = session.batch.episode_index
        p.gui_episode.min, p.gui_episode.max = int(indexes.min()), int(indexes.max())
        self._set_quietly(p.gui_keep, str(session.n_keep))
        self.table = EpisodeTable(session.report)
        self.table.set_marks(session.mark_codes())
        self.table_panel.show(self.table)
        self.views_panel.show(session)
        self._send_selection()
        self.show_episode(draw.first_flagged(session))
        p.gui_prediction.content = prediction_markdown(session.report, p.gui_policy.value)

    def _log_embedding(self) -> None:
        mode = self.panel.gui_colour_by.value
        self._embedding_notes = draw.draw_embedding(self.rec, self.cloud, self.session, mode)

    def begin_live(self, root: str) -> rr.RecordingStream:
        """Start a recording for the directory being recorded into; offline controls go off."""
        with self._lock:
            self.rec = self.make_recording()
            p = self.panel
            for handle in (p.gui_open, p.gui_rerun_audit, p.gui_recent, p.gui_path, p.gui_strategy,
                           p.gui_retention, p.gui_keep):  # fmt: skip
                handle.disabled = True
            p.gui_path.value = root
            p.gui_summary.content = f"**Live** · waiting for the first episode in `{root}`"
            return self.rec

    def show_live(
        self, session: DatasetSession, position: int, notes: dict[str, str], *, summary: str,
        status: str,
    ) -> None:  # fmt: skip
        """Live mode: ``session`` is the dataset so far, its newest episode already logged."""
        with self._lock:
            self.session, self._notes[position] = session, notes
            self._embedding_notes = {k: v for k, v in notes.items() if k == "embedding"}
            p = self.panel
            p.gui_summary.content, p.gui_status.content = summary, f"`{status}`"
            indexes = session.batch.episode_index
            p.gui_episode.min, p.gui_episode.max = int(indexes.min()), int(indexes.max())
            pca_2d, pca_3d = session.embedding()
            self.cloud.show(scene_points(pca_2d, pca_3d), self._colours()[0])
            self.apply_colours()
            self.table = EpisodeTable(session.report).keep_view_of(self.table)
            self.table_panel.show(self.table)
            self.views_panel.show(session)
            self._send_selection()
            self.show_episode(position)

    def set_retention_percent(self, percent: float) -> None:
        """Keep ``percent`` % of all episodes (slider)."""
        session = self.session
        session.set_keep(min(1.0, max(0.01, float(percent) / 100.0)))
        self._set_quietly(self.panel.gui_keep, str(session.n_keep))
        self._send_selection()

    def set_keep_text(self, text: str) -> None:
        """Keep a ``--keep``-style fraction or count (number field)."""
        session = self.session
        session.set_keep(text)
        percent = min(100, max(1, round(100 * session.n_keep / session.n_episodes)))
        self._set_quietly(self.panel.gui_retention, percent)
        self._send_selection()

    def _send_selection(self) -> None:
        """Re-send the embedding's class ids and the selection count line."""
        session = self.session
        draw.draw_selection(
            self.rec, self.cloud, session, self.panel.gui_colour_by.value,
            has_embedding="embedding" not in self._embedding_notes,
        )  # fmt: skip
        marks = session.marks
        by_hand = f" · by hand: keep {len(marks.keep)}, drop {len(marks.drop)}" if marks else ""
        self.panel.gui_selection.content = (
            selection_text(session.counts(), session.n_episodes, session.planner_error) + by_hand
        )
        self.views_panel.legend(session, self.panel.gui_colour_by.value)

    def set_strategy(self, strategy: str) -> Future | None:
        """Plan ``strategy`` in the background (cached per strategy) and re-log the embedding."""
        if self.session is None:
            return None

        def job() -> None:
            with self._lock:
                self.session.use_strategy(strategy)
                self._log_embedding()
                self._send_selection()

        return self._submit(f"planning the {strategy} coreset", job)

    def _colours(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(viser colours, explicit Rerun colours or None for class colours) for colour-by."""
        return draw.colours(self.session, self.panel.gui_colour_by.value)

    def apply_colours(self) -> None:
        """Colour the embedding by the colour-by choice (Rerun and the viser scene)."""
        if "embedding" in self._embedding_notes:
            return
        draw.draw_colours(self.rec, self.cloud, self.session, self.panel.gui_colour_by.value)
        self.views_panel.legend(self.session, self.panel.gui_colour_by.value)

    def show_episode_index(self, episode_index: float) -> None:
        """Show the episode with source index ``episode_index`` (episode picker)."""
        self.show_episode(self.session.batch.position_of(int(episode_index)))

    def show_episode(self, position: int) -> None:
        """Log the traces of the episode at ``position`` (once) and point the views at it."""
        session = self.session
        if position not in self._notes:
            self._notes[position] = draw.log_episode(self.rec, session, position, self.videos)
        result = session.report.episodes[position]
        self.episode_position = position
        draw.draw_episode(
            self.rec, session, position, {**self._notes[position], **self._embedding_notes},
            videos=self.videos, shown_groups=self.views_panel.shown_groups(),
        )  # fmt: skip
        self._set_quietly(self.panel.gui_episode, result.episode_index)
        self.panel.gui_episode_info.content = draw.episode_markdown(result)
        mark = session.marks.of(result.episode_index)
        self.table_panel.gui_mark_info.content = f"Mark: **{mark or 'none'}**"
        self.table_panel.refresh(position)
        self.cloud.highlight(position)

    def mark_shown(self, mark: str | None) -> None:
        """Mark the episode on view keep / drop (None: unmark); selection and store follow."""
        session = self.session
        if session.planner is None:
            raise CalibraError("marks need a coreset plan (not in live mode)")
        episode = int(session.report.episodes[self.episode_position].episode_index)
        marks = session.marks.mark(episode, mark)
        session.set_marks(marks)
        if self.marks_store is not None:
            self.marks_store.save(marks)
        self.table.set_marks(session.mark_codes())
        self._send_selection()
        self.show_episode(self.episode_position)
        self.note(f"episode {episode}: {'mark cleared' if mark is None else 'marked ' + mark}")

    def _on_scene_click(self, event: viser.SceneClickEvent) -> None:
        with self._lock:
            position = self.cloud.pick(event.ray_origin, event.ray_direction)
            if position is not None and self.session is not None:
                self.show_episode(position)

    def update_prediction(self) -> Future | None:
        """Predicted score for the chosen policy, computed in the background."""
        if self.session is None:
            return None
        report, policy = self.session.report, self.panel.gui_policy.value

        def job() -> None:
            self.panel.gui_prediction.content = prediction_markdown(report, policy)

        return self._submit(f"predicting for {policy}", job, quiet=True)

    def _export(self, label: str, make_job: Callable[..., Any], target: str) -> Future | None:
        if self.session is None or self.session.plan is None:
            self._error("no coreset to export (open a dataset with a coreset plan first)")
            return None
        return self._submit(f"{label} {target}", make_job(self.session, target, self.panel))

    def export_coreset(self, path: str) -> Future | None:
        """Write the current selection as a coreset list (JSON or CSV by suffix)."""
        return self._export("exporting the coreset to", exports.coreset_list_job, path)

    def export_dataset(self, out_dir: str) -> Future | None:
        """Copy the selected episodes into a new dataset in the source format."""
        return self._export("exporting the filtered dataset to", exports.dataset_copy_job, out_dir)

    def close(self) -> None:
        """Finish background work and flush the recording."""
        self.jobs.close()
        if self.rec is None:
            return
        try:
            self.rec.flush()
        except RuntimeError as err:  # Ctrl-C reaches the viewer's process group too: it went first
            sys.stderr.write(f"calibra inspect: the Rerun viewer closed first ({err})\n")
