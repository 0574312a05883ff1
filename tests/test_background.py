"""SideBySide: side tasks run in threads, and none outlives its block."""

from __future__ import annotations

import threading

import pytest

from calibra_engine.background import SideBySide


def test_result_and_exception_come_back():
    with SideBySide() as side:
        total = side.start(sum, [1, 2, 3])
        failing = side.start(int, "not a number")
    assert total.result() == 6
    with pytest.raises(ValueError):
        failing.result()


def test_block_waits_for_tasks_when_the_caller_raises():
    may_finish, finished = threading.Event(), threading.Event()

    def slow():
        may_finish.wait(10)
        finished.set()

    def release_later():
        threading.Timer(0.2, may_finish.set).start()

    with pytest.raises(RuntimeError), SideBySide() as side:
        side.start(slow)
        release_later()
        raise RuntimeError("the caller fails while the task runs")
    assert finished.is_set()  # the block did not end before its task


def test_tasks_run_in_other_threads():
    with SideBySide() as side:
        name = side.start(lambda: threading.current_thread().name)
    assert name.result() != threading.current_thread().name
