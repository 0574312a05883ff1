"""``calibra inspect`` end to end: the servers, the browser URL, clean shutdown, ``--save``."""

from __future__ import annotations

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

from calibra_engine.errors import CalibraError
from calibra_engine.package_data import demo_dir
from inspector import streams
from inspector.ports import check_port_free
from inspector.session import Planner, open_session
from inspector.viewer import RerunServer, new_recording, save_path_checked, start_rerun_server
from layouts.inspector import inspector_blueprint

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
    connect: str | None = None
    planner: Planner | None = None
    load_options: dict[str, Any] = field(default_factory=dict)
    rerun_server: RerunServer | None = None
    inspector: Any = None
    viser_server: Any = None
    watcher: Any = None
    live: Any = None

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
        import viser

        from inspector.controller import Inspector

        check_port_free(self.host, self.port, option="--port")
        if self.connect is None:
            self.rerun_server = start_rerun_server(
                host=self.host, grpc_port=self.rerun_port + 1, web_port=self.rerun_port
            )
        try:
            self.viser_server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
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
    streams.log_annotations(rec)
    streams.log_overview(rec, session.report)
    streams.log_verdict_log(rec, session.report)
    pca_2d, pca_3d = session.embedding()
    notes: dict[str, str] = {}
    if pca_2d is not None and np.isfinite(pca_2d).all(axis=1).any():
        streams.log_embedding(rec, session.report, pca_2d, pca_3d, session.class_ids())
    else:
        notes["embedding"] = f"No PCA embedding: {session.planner_error or 'no finite features'}."
    verdicts = session.report.verdicts
    order = np.concatenate([np.flatnonzero(verdicts == "FAIL"), np.flatnonzero(verdicts == "WARN")])
    positions = order[:max_episodes] if order.size else np.array([0])
    first_notes = {}
    for rank, position in enumerate(positions):
        episode_notes = streams.log_episode(rec, session.batch, session.report, int(position))
        first_notes = episode_notes if rank == 0 else first_notes
    notes.update(first_notes)
    streams.log_notes(rec, notes)
    first = session.report.episodes[int(positions[0])].episode_index
    rec.send_blueprint(
        inspector_blueprint(episode_index=first, has_3d=pca_3d is not None, notes=notes)
    )
    rec.flush()
    rec.disconnect()
    return out_file


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def serve_inspector(app: InspectorApp, *, open_browser: bool = True) -> int:
    """Start ``app``, print its URL, serve until Ctrl-C (or SIGTERM), shut down cleanly."""
    url = app.start()
    sys.stdout.write(f"calibra inspect: open {url}\n")
    if app.rerun_server is not None:
        sys.stdout.write(f"  (Rerun view: {app.rerun_server.viewer_url})\n")
    if app.watcher is not None:
        sys.stdout.write(f"  live mode: watching {app.watcher.root} (episodes appear as saved)\n")
    sys.stdout.write("  press Ctrl-C to stop\n")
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
