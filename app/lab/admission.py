"""Admission control for blocking work: a bounded thread pool that says "busy" instead of queueing forever.

:class:`WorkPool` runs blocking calls (an advance of a live session, building a session's model, loading
a scenario) on its own threads, apart from the threads that serve quick reads, with at most
``workers + queue`` calls admitted at once; one more raises :class:`PoolBusyError` at once (the API
answers 503 with ``Retry-After``). :class:`Gate` only counts (downloads streaming at once).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


class PoolBusyError(RuntimeError):
    """No room for more blocking work now; ``retry_after`` s is a fair wait."""

    def __init__(self, message: str, retry_after: int = 2) -> None:
        super().__init__(message)
        self.retry_after = retry_after


class Gate:
    """At most ``capacity`` holders at once; :meth:`enter` raises :class:`PoolBusyError` beyond."""

    def __init__(self, capacity: int, what: str) -> None:
        self.capacity = capacity
        self.what = what
        self._slots = threading.BoundedSemaphore(capacity)

    def enter(self) -> None:
        if not self._slots.acquire(blocking=False):
            raise PoolBusyError(f"the server is busy: {self.capacity} {self.what} already; try again shortly")

    def leave(self) -> None:
        self._slots.release()


class WorkPool:
    """``workers`` threads for blocking calls, admitting ``workers + queue`` at once."""

    def __init__(self, workers: int = 2, queue: int = 8, name: str = "mmlab-work") -> None:
        self.workers = workers
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name)
        self._gate = Gate(workers + queue, "blocking requests are running or waiting")

    async def run(self, fn: Callable[[], T]) -> T:
        """``fn()`` on a pool thread; :class:`PoolBusyError` when the pool is full. The slot is held until
        ``fn`` returns, even if the awaiting request goes away."""
        self._gate.enter()
        try:
            future = self._executor.submit(fn)
        except BaseException:
            self._gate.leave()
            raise
        future.add_done_callback(lambda _: self._gate.leave())
        return await asyncio.wrap_future(future)

    def shutdown(self) -> None:
        """Drop the calls not started; the running ones end on their own (they check the server's stop flag)."""
        self._executor.shutdown(wait=False, cancel_futures=True)
