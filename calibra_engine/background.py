"""Work that runs beside the caller, on the second core.

numpy, pyarrow and scipy's k-d tree release the GIL in their loops, so independent stages of
one audit (the duplicate search, the coverage summaries, the state column's scales) overlap
with the per-episode work. Results never depend on the timing: each stage reads the batch
and writes only its own arrays (the shared :func:`~calibra_engine.metrics._segments.memo`
is safe beside other threads).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

__all__ = ["beside"]

T = TypeVar("T")


def beside(function: Callable[..., T], /, *args: object, **kwargs: object) -> Future[T]:
    """Start ``function(*args, **kwargs)`` in its own thread; ``.result()`` waits for it.

    An exception raised by ``function`` is raised again by ``.result()``.
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="calibra")
    try:
        return pool.submit(function, *args, **kwargs)
    finally:
        pool.shutdown(wait=False)
