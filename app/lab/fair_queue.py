"""A fair queue: one FIFO per client, taken in turn, with a cap on what one client may run at once.

:class:`FairQueue` hands items to workers client by client (round robin over the clients that
have something waiting and are under their running cap), so one client queueing many items
delays its own items, not everyone else's. Pure bookkeeping under one condition variable; no
threads of its own.
"""

from __future__ import annotations

import threading
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class FairQueue(Generic[T]):
    """Items queued per client; :meth:`get` takes the next client in turn whose running count is under
    ``max_running_per_client``; :meth:`done` tells that a taken item has ended."""

    def __init__(self, max_running_per_client: int = 1) -> None:
        if max_running_per_client < 1:
            raise ValueError("max_running_per_client must be at least 1")
        self.max_running_per_client = max_running_per_client
        self._waiting: OrderedDict[str, deque[T]] = OrderedDict()
        self._running: dict[str, int] = {}
        self._cond = threading.Condition()
        self._closed = False

    def put(self, client: str, item: T) -> None:
        with self._cond:
            self._waiting.setdefault(client, deque()).append(item)
            self._cond.notify_all()

    def remove(self, match: Callable[[T], bool]) -> T | None:
        """Take the first waiting item ``match`` accepts out of the queue (None if there is none)."""
        with self._cond:
            for client, items in self._waiting.items():
                for item in items:
                    if match(item):
                        items.remove(item)
                        if not items:
                            del self._waiting[client]
                        return item
            return None

    def waiting(self, client: str | None = None) -> int:
        """Items waiting (one client's, or all)."""
        with self._cond:
            if client is not None:
                return len(self._waiting.get(client, ()))
            return sum(len(v) for v in self._waiting.values())

    def running(self, client: str) -> int:
        with self._cond:
            return self._running.get(client, 0)

    def _take_locked(self) -> tuple[str, T] | None:
        for client in list(self._waiting):
            if self._running.get(client, 0) >= self.max_running_per_client:
                continue
            items = self._waiting.pop(client)
            item = items.popleft()
            if items:
                self._waiting[client] = items  # to the back of the turn
            self._running[client] = self._running.get(client, 0) + 1
            return client, item
        return None

    def try_get(self) -> tuple[str, T] | None:
        """The next (client, item) in turn, or None if nothing may start now."""
        with self._cond:
            return self._take_locked()

    def get(self, timeout: float | None = None) -> tuple[str, T] | None:
        """Wait for the next (client, item) in turn; None when closed (or after ``timeout`` s)."""
        with self._cond:
            while not self._closed:
                taken = self._take_locked()
                if taken is not None:
                    return taken
                if not self._cond.wait(timeout):
                    return None
            return None

    def done(self, client: str) -> None:
        """A taken item of ``client`` ended: its running count drops, which may let its next item start."""
        with self._cond:
            left = self._running.get(client, 0) - 1
            if left > 0:
                self._running[client] = left
            else:
                self._running.pop(client, None)
            self._cond.notify_all()

    def close(self) -> list[T]:
        """Stop handing out items; the ones still waiting (to be ended by the caller)."""
        with self._cond:
            self._closed = True
            left = [item for items in self._waiting.values() for item in items]
            self._waiting.clear()
            self._cond.notify_all()
            return left
