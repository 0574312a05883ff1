"""one_blas_thread from several threads at once: one shared limit, restored by the last one out."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from calibra_engine.blas_threads import one_blas_thread

threadpoolctl = pytest.importorskip("threadpoolctl")


def _blas_threads() -> set[int]:
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS is loaded
    return {i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}


def test_limit_holds_until_the_last_thread_leaves(monkeypatch):
    """The first block in sets the limit, the last one out restores it, across threads.

    Checked on the calls made to threadpoolctl, not on OpenBLAS's reported thread count:
    with OpenBLAS 0.3.31 a count set from one thread is not always the one another thread
    reads back (after a block on the main thread, a worker's block reads 2), so the count
    cannot tell whether this module's bookkeeping is right.
    """
    calls = []

    class Limit:
        def restore_original_limits(self):
            calls.append("restore")

    def limits(**kwargs):
        calls.append(("set", kwargs["limits"]))
        return Limit()

    monkeypatch.setattr(threadpoolctl, "threadpool_limits", limits)
    worker_in, worker_may_leave, worker_left = (
        threading.Event(),
        threading.Event(),
        threading.Event(),
    )

    def worker():
        with one_blas_thread():
            worker_in.set()
            worker_may_leave.wait(10)
        worker_left.set()

    thread = threading.Thread(target=worker)
    thread.start()
    assert worker_in.wait(10)
    with one_blas_thread():  # entered second, left last
        worker_may_leave.set()
        assert worker_left.wait(10)
        assert calls == [("set", 1)]  # the worker leaving did not lift this block's limit
    thread.join(10)
    assert calls == [("set", 1), "restore"]


def test_nested_blocks_in_one_thread():
    original = _blas_threads()
    with one_blas_thread():
        with one_blas_thread():
            pass
        assert _blas_threads() <= {1}
    assert _blas_threads() == original
