"""``calibra inspect`` CLI paths without a browser, and the inspector's small kernels."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.coreset.keep import parse_keep
from calibra_engine.errors import OptionError
from inspector.classes import FILTERED, NOT_SELECTED, SELECTED, SelectionIndex, metric_colors
from inspector.ports import PortInUseError, check_port_free, choose_port, free_port, port_is_free
from inspector.scene import nearest_to_ray
from inspector.session import DatasetSession
from tests.inspector import chunks_of, read_rrd


def test_save_writes_an_rrd_of_the_demo(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    out = tmp_path / "demo.rrd"
    assert main(["inspect", "--save", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    chunks = read_rrd(out)
    positions = chunks_of(chunks, "/embedding/pca_2d", "Points2D:positions")[0]
    assert positions.size == 60 * 2
    # traces for the 11 flagged episodes of the demo (FAIL 7 + WARN 4)
    episodes = {p.split("/")[2] for p, _ in chunks if p.startswith("/episodes/")}
    assert len(episodes) == 11 and "7" in episodes


def test_port_in_use_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CALIBRA_HOME", str(tmp_path / "home"))
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        code = main(["inspect", "--no-open", "--port", str(port), "--rerun-port", str(free_port())])
    assert code == 2
    err = capsys.readouterr().err
    assert f"port {port} on 127.0.0.1 is in use" in err
    assert "pick another one with --port PORT" in err


def test_check_port_free_names_the_option():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        with pytest.raises(PortInUseError, match="--rerun-port"):
            check_port_free("127.0.0.1", busy.getsockname()[1], option="--rerun-port")


def test_save_of_a_missing_dataset_exits_2(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "missing"), "--save", str(tmp_path / "x.rrd")]) == 2
    assert "missing" in capsys.readouterr().err


def test_selection_index_is_a_prefix_of_the_order():
    # order over 5 eligible of 7 episodes; positions 2 and 5 filtered
    index = SelectionIndex.from_order(np.array([4, 0, 6, 1, 3]), {2: "FAIL", 5: "FAIL"}, 7)
    np.testing.assert_array_equal(
        index.class_ids(2),
        [SELECTED, NOT_SELECTED, FILTERED, NOT_SELECTED, SELECTED, FILTERED, NOT_SELECTED],
    )
    assert index.counts(2) == {"selected": 2, "filtered": 2, "not_selected": 3}
    assert index.counts(100) == {"selected": 5, "filtered": 2, "not_selected": 0}
    assert int((index.class_ids(100) == SELECTED).sum()) == 5


def _session(n_episodes: int) -> DatasetSession:
    from calibra_engine.batch import EpisodeBatch, offsets_from_lengths

    batch = EpisodeBatch(
        action=np.zeros((n_episodes * 3, 1), np.float32), state=None,
        timestamp_s=np.tile(np.arange(3) / 10.0, n_episodes),
        offsets=offsets_from_lengths([3] * n_episodes), episode_index=np.arange(n_episodes),
        fps_hz=10.0,
    )  # fmt: skip
    return DatasetSession("x", batch, report=None, planner=None)


@pytest.mark.parametrize(("text", "expected"), [("0.3", 18), ("18", 18), ("1", 1), ("1.0", 60)])
def test_keep_field_uses_the_engine_rule(text, expected):
    session = _session(60)
    assert session.set_keep(text) == expected
    assert session.keep_value == parse_keep(text)


def test_keep_field_rounds_as_the_cli_half_of_nine_is_five():
    session = _session(9)
    assert session.set_keep("0.5") == 5 and session.keep == 0.5


@pytest.mark.parametrize("text", ["0", "1.5", "-0.2", "x", "500"])
def test_keep_field_rejects(text):
    with pytest.raises(OptionError):
        _session(60).set_keep(text)


def test_nearest_to_ray_ignores_points_behind_and_far():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    # ray from z=2 looking down −z: point 0 is on it, point 2 is behind the origin
    assert nearest_to_ray(points, (0.0, 0.0, 2.0), (0.0, 0.0, -1.0), max_distance=0.1) == 0
    assert nearest_to_ray(points, (3.0, 3.0, 2.0), (0.0, 0.0, -1.0), max_distance=0.1) is None


def test_metric_colors_endpoints_are_viridis_and_nan_is_grey():
    colours = metric_colors(np.array([0.0, 1.0, np.nan]))
    np.testing.assert_array_equal(colours, [[68, 1, 84], [253, 231, 37], [110, 110, 110]])


def _time_wait_port() -> int:
    """A port whose only socket is in TIME_WAIT (the server side closed its connection first).

    The listener sets SO_REUSEADDR as viser's (asyncio's) does; Linux lets a new bind reuse a
    TIME_WAIT port only when both sockets set it.
    """
    with socket.socket() as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        accepted, _ = listener.accept()
        accepted.close()  # the side that closes first keeps TIME_WAIT on the server's port
        client.recv(1)
        client.close()
    return port


def test_a_time_wait_socket_does_not_block_a_restart():
    port = _time_wait_port()
    with socket.socket() as plain, pytest.raises(OSError):  # what the old probe hit
        plain.bind(("127.0.0.1", port))
    assert port_is_free("127.0.0.1", port)
    check_port_free("127.0.0.1", port, option="--port")
    assert choose_port("127.0.0.1", port, option="--port", explicit=True) == (port, "")


def test_a_taken_default_port_falls_back_and_says_so_an_explicit_one_is_an_error():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        chosen, note = choose_port("127.0.0.1", port, option="--port", explicit=False)
        assert chosen > port and port_is_free("127.0.0.1", chosen)
        assert (
            note == f"default port {port} on 127.0.0.1 is in use; using {chosen} (--port picks one)"
        )
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is in use"):
            choose_port("127.0.0.1", port, option="--port", explicit=True)
        # a span of two (Rerun web + gRPC) that starts just below the taken port moves past it
        start, _ = choose_port("127.0.0.1", port - 1, option="--rerun-port", explicit=False, span=2)
        assert start not in (port - 1, port)


def test_app_moves_a_default_rerun_port_off_the_panel_port():
    from inspector.app import InspectorApp

    port = free_port()
    app = InspectorApp(
        "x", port=port, explicit_port=True, rerun_port=port - 1, explicit_rerun_port=False
    )
    app._choose_ports()
    assert app.port == port and app.rerun_port not in (port - 1, port)
    assert app.rerun_port >= port + 1
    clash = InspectorApp("x", port=port, rerun_port=port - 1)
    with pytest.raises(OptionError, match="--rerun-port"):
        clash._choose_ports()


def _children(pid: int) -> set[int]:
    """Child process ids of ``pid`` (Linux /proc)."""
    found: set[int] = set()
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        found |= {int(c) for c in children.read_text().split()}
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_the_rerun_child_dies_when_the_inspector_is_sigkilled(tmp_path):
    port, rerun_port = free_port(), free_port()
    while abs(rerun_port - port) <= 1:
        rerun_port = free_port()
    env = {**os.environ, "CALIBRA_HOME": str(tmp_path / "home")}
    process = subprocess.Popen(
        [sys.executable, "-m", "calibra_engine.cli", "inspect", "--no-open",
         "--port", str(port), "--rerun-port", str(rerun_port)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, cwd=tmp_path, text=True,
    )  # fmt: skip
    children: set[int] = set()
    try:
        for line in process.stdout:  # the URL line comes once both servers listen
            if "open http" in line:
                break
        assert process.poll() is None, "the inspector did not start"
        children = _children(process.pid)
        assert children, "no rerun child process"
        assert not port_is_free("127.0.0.1", rerun_port)
        process.kill()  # SIGKILL: no cleanup code of calibra runs
        process.wait(timeout=10)
        deadline = time.monotonic() + 20
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(c) for c in children), "the rerun child outlived the inspector"
        ports = (port, rerun_port, rerun_port + 1)
        while not all(port_is_free("127.0.0.1", p) for p in ports) and time.monotonic() < deadline:
            time.sleep(0.1)  # the kernel closes a dead process's listening sockets soon after
        assert [p for p in ports if not port_is_free("127.0.0.1", p)] == []
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        for child in children:  # a failed run leaves no orphan behind
            if _alive(child):
                os.kill(child, signal.SIGKILL)
        process.stdout.close()


def test_summary_counts_one_episode_in_the_singular():
    from types import SimpleNamespace

    from inspector.panel import summary_markdown

    report = SimpleNamespace(
        episodes=[0, 1, 2],
        verdict_counts=lambda: {"PASS": 1, "WARN": 1, "FAIL": 1},
        flag_counts=lambda: {"dropped_frames": 1, "idle": 2},
        dataset={},
    )
    assert summary_markdown(report).splitlines()[1:] == [
        "- dropped_frames: 1 episode",
        "- idle: 2 episodes",
    ]
