"""Where the Rerun recording goes: a loopback web viewer (child ``rerun`` process), a file, or
an already running viewer."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import rerun as rr

from calibra_engine.errors import CalibraError, MissingDependencyError
from inspector.ports import check_port_free, wait_for_port

__all__ = [
    "RerunServer",
    "die_with_parent",
    "new_recording",
    "save_path_checked",
    "start_rerun_server",
]

_PR_SET_PDEATHSIG = 1  # linux/prctl.h

APPLICATION_ID = "calibra_inspect"


def new_recording() -> rr.RecordingStream:
    """A fresh recording of the inspector application (one per opened dataset)."""
    return rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))


@dataclass
class RerunServer:
    """A ``rerun --serve-web`` child process bound to one host.

    Attributes
    ----------
    grpc_url : str
        What recordings connect to (``rerun+http://host:port/proxy``).
    viewer_url : str
        The web viewer, already pointed at ``grpc_url`` (WebGL renderer).
    """

    process: subprocess.Popen
    grpc_url: str
    viewer_url: str

    def connect(self, rec: rr.RecordingStream) -> None:
        """Stream ``rec`` to this server."""
        rec.connect_grpc(self.grpc_url)

    def close(self, *, timeout_s: float = 5.0) -> None:
        """Stop the child process (terminate, then kill after ``timeout_s``)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=timeout_s)


def _rerun_command() -> list[str]:
    """The viewer binary itself (so terminating the child stops the server, not a wrapper)."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.is_file():
            return [str(binary)]
    except ImportError:
        pass
    exe = shutil.which("rerun")
    if exe is None:
        raise MissingDependencyError("the rerun CLI is missing; pip install rerun-sdk")
    return [exe]


def die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` that makes the child die (SIGKILL) when this process ends, or None.

    Linux only (``prctl(PR_SET_PDEATHSIG)``): the kernel signals the child when the parent
    exits for any reason, SIGKILL and the OOM killer included, so a ``rerun --serve-web``
    child never outlives ``calibra inspect`` and keeps its ports. The signal follows the
    thread that started the child, so start it from the main thread. A parent that died
    before the child's ``prctl`` is caught by comparing the child's parent id afterwards.
    Elsewhere None: :meth:`RerunServer.close` is then the only stop.
    """
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec() -> None:  # runs in the child between fork and exec: no allocation-heavy work
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)

    return preexec


def start_rerun_server(
    *, host: str, grpc_port: int, web_port: int, memory_limit: str = "25%"
) -> RerunServer:
    """Start ``rerun --serve-web`` on ``host`` (gRPC on ``grpc_port``, web viewer on ``web_port``).

    Raises
    ------
    PortInUseError
        Either port is taken (the message suggests ``--rerun-port``).
    CalibraError
        The viewer did not start within 20 s (its stderr is in the message).
    """
    check_port_free(host, web_port, option="--rerun-port")
    check_port_free(host, grpc_port, option="--rerun-port")
    command = [
        *_rerun_command(),
        "--serve-web",
        "--bind",
        host,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
        "--server-memory-limit",
        memory_limit,
    ]
    # output to a file, not a pipe: a chatty child never blocks on a full pipe. A session of
    # its own keeps a terminal Ctrl-C from reaching the viewer before calibra has flushed
    # to it; calibra stops it in close(), and the kernel kills it if calibra dies first.
    with tempfile.TemporaryFile() as log:
        process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=log,
            start_new_session=True,
            preexec_fn=die_with_parent(),
        )
        if not (wait_for_port(host, grpc_port, timeout_s=20) and wait_for_port(host, web_port)):
            process.kill()
            process.wait(timeout=5)
            log.seek(0)
            raise CalibraError(
                f"the Rerun web viewer did not start on {host}:{web_port}: "
                f"{log.read().decode(errors='replace').strip()[-500:]}"
            )
    grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
    viewer_url = f"http://{host}:{web_port}/?url={quote(grpc_url, safe='')}&renderer=webgl"
    return RerunServer(process=process, grpc_url=grpc_url, viewer_url=viewer_url)


def save_path_checked(path: str | Path) -> Path:
    """``path`` as a Path whose directory exists (for ``--save``)."""
    path = Path(path)
    if not path.parent.exists():
        raise CalibraError(f"cannot write {path}: directory {path.parent} does not exist")
    return path
