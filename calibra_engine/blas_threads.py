"""BLAS thread limits for thin linear algebra on machines that are busy or have few cores."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

__all__ = ["one_blas_thread"]

_lock = threading.Lock()
_depth = 0  # blocks inside one_blas_thread right now, over every thread
_limit = None  # the active threadpoolctl limit while _depth > 0


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Single-threaded BLAS/LAPACK inside the block (threadpoolctl; a no-op without it).

    For thin products and small decompositions (≤ 512 columns): they gain little from
    threads, while on a busy 2-core machine OpenBLAS's spinning threads made a
    240 × 240 ``eigh`` take 0.1–2.4 s instead of 0.02 s and the 200,000 × 100 covariance
    6–8 s instead of 0.3 s. threadpoolctl comes with scikit-learn.

    The limit is process-wide (OpenBLAS has one thread count), so blocks entered from
    several threads at once (the audit runs its coverage summaries beside the per-episode
    work) share one limit: the first block sets it, the last one out restores the original.
    """
    global _depth, _limit
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - scikit-learn depends on it
        yield
        return
    with _lock:
        if _depth == 0:
            _limit = threadpool_limits(limits=1, user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _limit is not None:
                _limit.restore_original_limits()
                _limit = None
