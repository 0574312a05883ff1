"""``calibra inspect`` end to end: the servers, the browser URL, clean shutdown, ``--save``."""

from __future__ import annotations

import contextlib
import io
import signal
import sys
import threading
import time
import webbrowser
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import rerun as rr

from calibra_engine.errors import CalibraError, OptionError
from calibra_engine.package_data import demo_dir
from inspector import draw, streams
from inspector.ports import choose_port
from inspector.session import Planner, open_session
from inspector.viewer import RerunServer, new_recording, save_path_checked, start_rerun_server

__all__ = ["DEMO_PATH", "InspectorApp", "serve_inspector", "write_recording"]

DEMO_PATH = demo_dir()


@dataclass
class InspectorApp:
    """The viser panel plus the Rerun destination, started and stopped together.

    Parameters
    ----------
    path : str
        Dataset to open at start.
    host : str, default="127.0.0.1"
    port : int, default=8080
        viser panel port.
    rerun_port : int, default=9090
        Rerun web viewer port; its gRPC server listens on ``rerun_port + 1``.
    explicit_port, explicit_rerun_port : bool, default=True
        The user chose ``port`` / ``rerun_port``: taken is an error. False (the CLI's
        defaults): a taken port falls back to the next free one, said in :attr:`notes`.
    connect : str or None
        Stream to this running viewer (``rerun+http://…/proxy``) instead of serving one.
    planner : Planner or None
    watcher : calibra_engine.watch.Watcher or None
        Live mode (``--watch DIR``): show the episodes it scores as they arrive instead of
        opening ``path`` (:mod:`inspector.live`).
    """

    path: str
    host: str = "127.0.0.1"
    port: int = 8080
    rerun_port: int = 9090
    explicit_port: bool = True
    explicit_rerun_port: bool = True
    connect: str | None = None
    planner: Planner | None = None
    load_options: dict[str, Any] = field(default_factory=dict)
    rerun_server: RerunServer | None = None
    inspector: Any = None
    viser_server: Any = None
    watcher: Any = None
    live: Any = None
    notes: list[str] = field(default_factory=list)

    @property
    def url(self) -> str:
        """The panel URL the user opens."""
        return f"http://{self.host}:{self.port}/"

    def start(self) -> str:
        """Start both servers and begin opening ``path``; returns the panel URL.

        Raises
        ------
        PortInUseError
            ``port`` or the Rerun ports are taken (the message names the option).
        """
        from inspector.controller import Inspector
        from inspector.page import embed_viewer, quiet_viser_server

        self._choose_ports()
        if self.connect is None:
            self.rerun_server = start_rerun_server(
                host=self.host, grpc_port=self.rerun_port + 1, web_port=self.rerun_port
            )
        try:
            self.viser_server = quiet_viser_server(host=self.host, port=self.port)
            if self.rerun_server is not None:  # one window: the viewer docked in the panel page
                embed_viewer(self.viser_server, self.rerun_server.viewer_url)
            self.inspector = Inspector(
                self.viser_server,
                make_recording=self._make_recording,
                planner=self.planner,
                viewer_url=self.rerun_server.viewer_url if self.rerun_server else None,
                export_dir=str(Path.cwd()),
                initial_path=self.path,
                load_options=self.load_options,
            )
            if self.watcher is not None:
                from inspector.live import start_live

                self.live = start_live(self.inspector, self.watcher)
        except BaseException:
            self.close()
            raise
        if self.watcher is None:
            self.inspector.open(self.path)
        return self.url

    def _choose_ports(self) -> None:
        """Settle :attr:`port` and :attr:`rerun_port` (and its gRPC port) before binding.

        Raises
        ------
        PortInUseError
            An explicit port is taken, or no default one is free nearby.
        OptionError
            The explicit ports overlap (the panel's port is the viewer's or its gRPC one).
        """
        self.port, note = choose_port(
            self.host, self.port, option="--port", explicit=self.explicit_port
        )
        self.notes += [note] if note else []
        if self.connect is not None:
            return
        start = self.rerun_port
        while True:  # the viewer's web + gRPC span must not hold the panel's port
            self.rerun_port, note = choose_port(
                self.host, start, option="--rerun-port", explicit=self.explicit_rerun_port, span=2
            )
            if self.port not in (self.rerun_port, self.rerun_port + 1):
                break
            if self.explicit_rerun_port:
                raise OptionError(
                    f"--rerun-port {self.rerun_port} uses ports {self.rerun_port} and "
                    f"{self.rerun_port + 1}; the panel's --port {self.port} must be another one"
                )
            start = self.rerun_port + 2
        self.notes += [note] if note else []

    def _make_recording(self) -> rr.RecordingStream:
        rec = new_recording()
        if self.rerun_server is not None:
            self.rerun_server.connect(rec)
        else:
            rec.connect_grpc(self.connect)
        return rec

    def close(self) -> None:
        """Stop live mode, the panel, the recording and the Rerun child process (idempotent)."""
        if self.live is not None:
            self.live.stop()
            self.live = None
        if self.inspector is not None:
            self.inspector.close()
            if self.inspector.rec is not None:
                self.inspector.rec.disconnect()
            self.inspector = None
        if self.viser_server is not None:
            with contextlib.redirect_stdout(io.StringIO()):  # viser's "(viser) Server stopped"
                self.viser_server.stop()
            self.viser_server = None
        if self.rerun_server is not None:
            self.rerun_server.close()
            self.rerun_server = None


def write_recording(
    path: str,
    out_file: str | Path,
    *,
    planner: Planner | None,
    max_episodes: int = 200,
    load_options: dict[str, Any] | None = None,
) -> Path:
    """Write every inspector view of ``path`` to an ``.rrd`` file (``--save``).

    Traces are logged for the flagged episodes (FAIL, then WARN; at most ``max_episodes``),
    or the first episode when none is flagged; the blueprint shows the first of them.
    """
    out_file = save_path_checked(out_file)
    session = open_session(path, planner=planner, **(load_options or {}))
    rec = new_recording()
    rec.save(out_file)
    draw.draw_session(rec, session)
    pca_2d, pca_3d = session.embedding()
    notes: dict[str, str] = {}
    if pca_2d is not None and np.isfinite(pca_2d).all(axis=1).any():
        streams.log_embedding(rec, session.report, pca_2d, pca_3d, session.class_ids())
        notes.update(draw.legend_notes(rec, session))
    else:
        notes["embedding"] = f"No PCA embedding: {session.planner_error or 'no finite features'}."
    verdicts = session.report.verdicts
    order = np.concatenate([np.flatnonzero(verdicts == "FAIL"), np.flatnonzero(verdicts == "WARN")])
    positions = order[:max_episodes] if order.size else np.array([0])
    videos = draw.episode_videos(session)
    first_notes = {}
    for rank, position in enumerate(positions):
        episode_notes = draw.log_episode(rec, session, int(position), videos)
        first_notes = episode_notes if rank == 0 else first_notes
    notes.update(first_notes)
    draw.draw_episode(rec, session, int(positions[0]), notes, videos=videos)
    rec.flush()
    rec.disconnect()
    return out_file


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def serve_inspector(app: InspectorApp, *, open_browser: bool = True) -> int:
    """Start ``app``, print its URL, serve until Ctrl-C (or SIGTERM), shut down cleanly."""
    url = app.start()
    for note in app.notes:
        sys.stdout.write(f"calibra inspect: {note}\n")
    if app.watcher is not None:
        sys.stdout.write(f"calibra inspect: live mode, watching {app.watcher.root}\n")
    sys.stdout.write(f"calibra inspect: open {url}  (panel and Rerun view; Ctrl-C stops)\n")
    sys.stdout.flush()
    if open_browser:
        threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        while True:
            time.sleep(0.25)
    except KeyboardInterrupt:
        sys.stdout.write("calibra inspect: shutting down\n")
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        app.close()


def demo_or(path: str | None) -> str:
    """``path``, or the embedded demo dataset when None.

    Raises
    ------
    CalibraError
        No path and the demo is missing (neither packaged nor in the source tree).
    """
    if path is not None:
        return path
    if not DEMO_PATH.exists():
        raise CalibraError(f"no PATH given and the embedded demo is missing at {DEMO_PATH}")
    return str(DEMO_PATH)
