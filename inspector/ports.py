"""TCP port checks for the inspector's servers (clear errors instead of bind tracebacks)."""

from __future__ import annotations

import socket
import time

from calibra_engine.errors import CalibraError

__all__ = ["PortInUseError", "check_port_free", "free_port", "wait_for_port"]


class PortInUseError(CalibraError):
    """A requested port is taken; the message names the option that picks another."""


def check_port_free(host: str, port: int, *, option: str) -> None:
    """Raise :class:`PortInUseError` when ``host:port`` cannot be bound.

    Parameters
    ----------
    option : str
        The command-line option that sets this port (named in the message).
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, port))
        except OSError as err:
            raise PortInUseError(
                f"port {port} on {host} is in use ({err.strerror}); "
                f"pick another one with {option} PORT"
            ) from err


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
