"""BLAS thread limits for thin linear algebra on machines that are busy or have few cores."""

from __future__ import annotations

import contextlib

__all__ = ["one_blas_thread"]


def one_blas_thread() -> contextlib.AbstractContextManager:
    """Single-threaded BLAS/LAPACK inside the block (threadpoolctl; a no-op without it).

    For thin products and small decompositions (≤ 512 columns): they gain little from
    threads, while on a busy 2-core machine OpenBLAS's spinning threads made a
    240 × 240 ``eigh`` take 0.1–2.4 s instead of 0.02 s and the 200,000 × 100 covariance
    6–8 s instead of 0.3 s. threadpoolctl comes with scikit-learn.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - scikit-learn depends on it
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")
