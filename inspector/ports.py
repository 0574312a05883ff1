"""TCP port checks for the inspector's servers (clear errors instead of bind tracebacks).

Probes bind with ``SO_REUSEADDR``, as the servers themselves do, so a socket left in
TIME_WAIT by a previous run (the browser's connections to it) does not block a restart; a
port some process listens on still fails the probe.
"""

from __future__ import annotations

import socket
import time

from calibra_engine.errors import CalibraError

__all__ = [
    "PortInUseError",
    "check_port_free",
    "choose_port",
    "free_port",
    "port_is_free",
    "wait_for_port",
]

FALLBACK_TRIES = 50


class PortInUseError(CalibraError):
    """A requested port is taken; the message names the option that picks another."""


def _probe(host: str, port: int) -> OSError | None:
    """None when ``host:port`` can be bound with ``SO_REUSEADDR``, else the bind error."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as err:
            return err
    return None


def port_is_free(host: str, port: int) -> bool:
    """True when a server could bind ``host:port`` now (TIME_WAIT sockets do not count)."""
    return _probe(host, port) is None


def check_port_free(host: str, port: int, *, option: str) -> None:
    """Raise :class:`PortInUseError` when ``host:port`` cannot be bound.

    Parameters
    ----------
    option : str
        The command-line option that sets this port (named in the message).
    """
    err = _probe(host, port)
    if err is not None:
        raise PortInUseError(
            f"port {port} on {host} is in use ({err.strerror}); pick another one with {option} PORT"
        ) from err


def choose_port(
    host: str, port: int, *, option: str, explicit: bool, span: int = 1
) -> tuple[int, str]:
    """The port to serve on: ``port`` itself, or for a default the next free one after it.

    Parameters
    ----------
    port : int
        The requested (explicit) or default first port.
    option : str
        The command-line option that sets this port (named in messages).
    explicit : bool
        The user gave ``port``: a taken port is an error, never silently moved.
    span : int, default=1
        Consecutive ports needed from the chosen one (2 for Rerun's web + gRPC ports).

    Returns
    -------
    port : int
    note : str
        Empty when ``port`` was free, else a line saying which port is used instead.

    Raises
    ------
    PortInUseError
        ``explicit`` and a port of the span is taken, or no free span within
        :data:`FALLBACK_TRIES` ports after the default.
    """
    if explicit:
        for offset in range(span):
            check_port_free(host, port + offset, option=option)
        return port, ""
    for candidate in range(port, min(port + FALLBACK_TRIES, 65536 - span)):
        if all(port_is_free(host, candidate + offset) for offset in range(span)):
            if candidate == port:
                return port, ""
            return candidate, (
                f"default port {port} on {host} is in use; using {candidate} ({option} picks one)"
            )
    raise PortInUseError(
        f"ports {port}..{port + FALLBACK_TRIES - 1} on {host} are all in use; "
        f"pick one with {option} PORT"
    )


def free_port(host: str = "127.0.0.1") -> int:
    """A port on ``host`` that was free a moment ago (bind port 0, read it, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def wait_for_port(host: str, port: int, *, timeout_s: float = 15.0) -> bool:
    """Wait until something accepts connections on ``host:port``; False after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.settimeout(0.2)
            if probe.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.05)
    return False
