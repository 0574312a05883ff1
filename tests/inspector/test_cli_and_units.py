"""``calibra inspect`` CLI paths without a browser, and the inspector's small kernels."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from calibra_engine.cli import main
from calibra_engine.errors import OptionError
from inspector.classes import FILTERED, NOT_SELECTED, SELECTED, SelectionIndex, metric_colors
from inspector.ports import PortInUseError, check_port_free, free_port
from inspector.scene import nearest_to_ray
from inspector.session import parse_keep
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


@pytest.mark.parametrize(
    ("text", "expected"), [("0.3", 18), ("18", 18), ("1", 1), ("1.0", 60), ("500", 60)]
)
def test_parse_keep(text, expected):
    assert parse_keep(text, 60) == expected


@pytest.mark.parametrize("text", ["0", "1.5", "-0.2", "x"])
def test_parse_keep_rejects(text):
    with pytest.raises(OptionError):
        parse_keep(text, 60)


def test_nearest_to_ray_ignores_points_behind_and_far():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 5.0]])
    # ray from z=2 looking down −z: point 0 is on it, point 2 is behind the origin
    assert nearest_to_ray(points, (0.0, 0.0, 2.0), (0.0, 0.0, -1.0), max_distance=0.1) == 0
    assert nearest_to_ray(points, (3.0, 3.0, 2.0), (0.0, 0.0, -1.0), max_distance=0.1) is None


def test_metric_colors_endpoints_are_viridis_and_nan_is_grey():
    colours = metric_colors(np.array([0.0, 1.0, np.nan]))
    np.testing.assert_array_equal(colours, [[68, 1, 84], [253, 231, 37], [110, 110, 110]])
