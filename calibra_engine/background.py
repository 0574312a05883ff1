"""Work that runs beside the caller, on the second core.

numpy, pyarrow and scipy's k-d tree release the GIL in their loops, so independent stages of
one audit (the duplicate search, the coverage summaries, the state column's scales) overlap
with the per-episode work. Results never depend on the timing: each stage reads the batch
and writes only its own arrays (the shared :func:`~calibra_engine.metrics._segments.memo`
is safe beside other threads). Code that runs beside other threads must not use
``warnings.catch_warnings`` (it swaps process-wide filters).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
from types import TracebackType
from typing import TypeVar

__all__ = ["SideBySide"]

T = TypeVar("T")


class SideBySide:
    """A block whose side tasks run in their own threads and all end before the block does.

    Examples
    --------
    >>> with SideBySide() as side:
    ...     total = side.start(sum, [1, 2, 3])
    ...     other = max(4, 5)  # meanwhile, on this thread
    >>> total.result() + other
    11

    Leaving the block, normally or by an exception, waits for every task started in it, so
    no work outlives the call that started it (an error in the caller does not leave a
    thread running into the next call). ``.result()`` re-raises a task's exception.
    """

    def __enter__(self) -> SideBySide:
        self._futures: list[Future] = []
        return self

    def start(self, function: Callable[..., T], /, *args: object, **kwargs: object) -> Future[T]:
        """Run ``function(*args, **kwargs)`` in a new thread; ``.result()`` waits for it."""
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="calibra")
        try:
            future = pool.submit(function, *args, **kwargs)
        finally:
            pool.shutdown(wait=False)
        self._futures.append(future)
        return future

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        wait(self._futures)
