"""Incomplete requests bounded: a deadline to read each request whole, and a cap on those still being read.

uvicorn times out idle keep-alive connections but not a request whose headers or body trickle in (slowloris:
hundreds of connections that send a byte a second stay open for ever). :func:`guarded_http` makes uvicorn's
HTTP protocol class that adds two bounds:

- a request (from its first byte to the end of its body), and a new connection's first byte, must arrive
  within ``read_timeout`` s (0.8 to 1 times it, at random), else the server answers 408 and closes the
  connection;
- at most ``max_reading`` connections may be part-way through a request at once: one more closes the
  connection that has been reading the longest (408), so a crowd of slow senders cannot hold the others.

A request that arrives whole in one read (what every ordinary client sends, ``/health`` included) is never
counted, so the cap never touches it. A request reaches the app only once it has arrived whole, or once
64 KiB of its body (uvicorn's high-water mark) are buffered, or at once when it expects ``100-continue``: a
slow sender costs a parser and a timer, not a running request.
"""

from __future__ import annotations

import asyncio
import json
import random
from collections import OrderedDict
from typing import Any

from uvicorn.protocols.http.flow_control import HIGH_WATER_LIMIT
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

TIMEOUT_BODY = json.dumps({"detail": "request timeout: the request did not arrive whole in time; send it again"}).encode()
TIMEOUT_RESPONSE = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\nconnection: close\r\n"
                    b"content-length: " + str(len(TIMEOUT_BODY)).encode() + b"\r\n\r\n" + TIMEOUT_BODY)


class _Guarded(HttpToolsProtocol):
    read_timeout: float = 10.0
    max_reading: int = 1000
    reading: OrderedDict[_Guarded, None]
    """Connections part-way through a request, oldest first (shared by every connection of one server)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._deadline: asyncio.TimerHandle | None = None
        self._held: tuple[Any, Any] | None = None
        """A request waiting for the rest of its (small) body before the app sees it: (cycle, app)."""

    # ----- the two bounds -----------------------------------------------------------------------------
    def _arm(self) -> None:
        self._disarm()  # staggered over the deadline's last fifth: a crowd that came at once is not closed at once
        self._deadline = self.loop.call_later(self.read_timeout * random.uniform(0.8, 1.0), self._time_out)

    def _disarm(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _start_reading(self) -> None:
        self._arm()
        self.reading[self] = None
        while len(self.reading) > self.max_reading:
            oldest = next(iter(self.reading))
            oldest._time_out()

    def _done_reading(self) -> None:
        self._disarm()
        self.reading.pop(self, None)

    def _time_out(self) -> None:
        self._done_reading()
        if self.transport.is_closing():
            return
        if self.cycle is None or not self.cycle.response_started:
            self.transport.write(TIMEOUT_RESPONSE)
        self.transport.close()

    # ----- uvicorn's protocol hooks -----------------------------------------------------------------------
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()  # its first byte is due within the deadline too (not counted as reading until it comes)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._start_reading()

    def _start_asgi_task(self, cycle: Any, app: Any) -> None:
        if self in self.reading and not self.expect_100_continue:
            self._held = (cycle, app)  # started by on_message_complete
            return
        super()._start_asgi_task(cycle, app)

    def _release(self) -> None:
        if self._held is not None:
            cycle, app = self._held
            self._held = None
            super()._start_asgi_task(cycle, app)

    def on_body(self, body: bytes) -> None:
        super().on_body(body)
        if self._held is not None and len(self._held[0].body) > HIGH_WATER_LIMIT:
            self._release()  # a large body: the app reads the rest as it comes (uvicorn paused reading)

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._done_reading()
        self._release()

    def connection_lost(self, exc: Exception | None) -> None:
        self._done_reading()
        self._held = None
        super().connection_lost(exc)


def guarded_http(read_timeout: float, max_reading: int) -> type[HttpToolsProtocol]:
    """uvicorn's httptools protocol with the bounds above (a class per server: the count is the server's)."""
    return type("GuardedHttpProtocol", (_Guarded,), {"read_timeout": read_timeout, "max_reading": max_reading,
                                                       "reading": OrderedDict()})
