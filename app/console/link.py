"""Calls over a multiprocessing connection: the console process asks, the server process answers.

:class:`LinkClient` (console process) sends ``("call", id, target, name, args, kwargs)`` and waits
for the matching ``("reply", id, ok, value)``; any thread may call, one receiver thread hands out
the replies. :class:`LinkServer` (server process) answers with ``handler(target, name, args,
kwargs)``: the calls named ``inline`` (quick reads such as a frame) in its receiver thread, the
others in a few worker threads, so that a slow call (a model build) never holds up the frames of
the other tabs. Messages that are not calls or replies go to ``on_message``.

An exception crosses as (type name, message) and is raised again on the calling side as the
same type when it is one of :data:`PASSED_ERRORS`, else as :class:`RemoteError`.
"""

from __future__ import annotations

import itertools
import logging
import threading
from collections.abc import Callable, Collection
from concurrent.futures import ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any

from pydantic import ValidationError

from app.console.forms import InputError
from app.lab.protocol import SessionError, SessionLimitError
from sim.scenario import describe_validation_error

log = logging.getLogger(__name__)


class RemoteError(RuntimeError):
    """The other process failed in a way the caller has no type for."""


class LinkClosedError(SessionError):
    """The other process is gone (or stopping): nothing can be asked of it."""


PASSED_ERRORS: dict[str, type[Exception]] = {
    cls.__name__: cls for cls in (SessionError, SessionLimitError, InputError, LinkClosedError, ValueError, KeyError,
                                  TimeoutError, AttributeError)}

Handler = Callable[[str, str, tuple[Any, ...], dict[str, Any]], Any]


def encode_error(exc: BaseException) -> tuple[str, str]:
    """(type name, message) of an exception; a pydantic refusal becomes a ValueError naming the field."""
    if isinstance(exc, ValidationError):
        return "ValueError", describe_validation_error(exc)
    if isinstance(exc, KeyError) and exc.args:
        return "KeyError", str(exc.args[0])
    if isinstance(exc, ValueError) and type(exc).__name__ not in PASSED_ERRORS:  # a LabError: its message names the field
        return "ValueError", str(exc)
    return type(exc).__name__, str(exc)


def decode_error(kind: str, message: str) -> Exception:
    cls = PASSED_ERRORS.get(kind)
    return cls(message) if cls is not None else RemoteError(f"{kind}: {message}")


class _Pending:
    __slots__ = ("done", "ok", "value")

    def __init__(self) -> None:
        self.done = threading.Event()
        self.ok = False
        self.value: Any = None


class LinkClient:
    """The asking side; :meth:`call` blocks until the reply (or ``timeout`` s, or the link closing)."""

    def __init__(self, conn: Connection, on_message: Callable[[tuple[Any, ...]], None] | None = None,
                 timeout: float = 30.0) -> None:
        self._conn = conn
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._ids = itertools.count()
        self._on_message = on_message
        self.timeout = timeout
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="mmlab-link-client", daemon=True)
        self._thread.start()

    def send(self, message: tuple[Any, ...]) -> None:
        with self._send_lock:
            self._conn.send(message)

    def call(self, target: str, name: str, *args: Any, **kwargs: Any) -> Any:
        if self.closed.is_set():
            raise LinkClosedError("the lab server is not reachable; reload the page")
        pending = _Pending()
        cid = next(self._ids)
        with self._lock:
            self._pending[cid] = pending
        try:
            self.send(("call", cid, target, name, args, kwargs))
        except (OSError, ValueError) as exc:
            with self._lock:
                self._pending.pop(cid, None)
            raise LinkClosedError(f"the lab server is not reachable ({exc}); reload the page") from None
        if not pending.done.wait(self.timeout):
            with self._lock:
                self._pending.pop(cid, None)
            raise TimeoutError(f"the lab server did not answer '{name}' within {self.timeout:g} s")
        if pending.ok:
            return pending.value
        raise decode_error(*pending.value)

    def _receive(self) -> None:
        try:
            while True:
                message = self._conn.recv()
                if message[0] == "reply":
                    _, cid, ok, value = message
                    with self._lock:
                        pending = self._pending.pop(cid, None)
                    if pending is not None:
                        pending.ok, pending.value = ok, value
                        pending.done.set()
                elif self._on_message is not None:
                    self._on_message(message)
        except (EOFError, OSError):
            pass
        finally:
            self._close_pending()

    def _close_pending(self) -> None:
        self.closed.set()
        with self._lock:
            pending, self._pending = list(self._pending.values()), {}
        for p in pending:
            p.ok, p.value = False, ("LinkClosedError", "the lab server closed the link; reload the page")
            p.done.set()

    def close(self) -> None:
        self.closed.set()
        self._conn.close()


class LinkServer:
    """The answering side: serves calls until the connection closes, then runs ``on_closed``."""

    def __init__(self, conn: Connection, handler: Handler, *, inline: Collection[str] = (), workers: int = 4,
                 on_message: Callable[[tuple[Any, ...]], None] | None = None,
                 on_closed: Callable[[], None] | None = None) -> None:
        self._conn = conn
        self._handler = handler
        self._inline = frozenset(inline)
        self._on_message = on_message
        self._on_closed = on_closed
        self._send_lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mmlab-link")
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="mmlab-link-server", daemon=True)
        self._thread.start()

    def send(self, message: tuple[Any, ...]) -> bool:
        """Send a message; False if the connection is gone."""
        try:
            with self._send_lock:
                self._conn.send(message)
            return True
        except (OSError, ValueError):
            return False

    def _answer(self, cid: int, target: str, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
        try:
            reply: tuple[Any, ...] = ("reply", cid, True, self._handler(target, name, args, kwargs))
        except Exception as exc:
            if not isinstance(exc, (ValueError, KeyError, TimeoutError)):
                log.exception("console call %s.%s failed", target, name)
            reply = ("reply", cid, False, encode_error(exc))
        if not self.send(reply):
            log.debug("reply to %s.%s not sent: the link is closed", target, name)

    def _receive(self) -> None:
        try:
            while True:
                message = self._conn.recv()
                if message[0] == "call":
                    _, cid, target, name, args, kwargs = message
                    if name in self._inline:
                        self._answer(cid, target, name, args, kwargs)
                    else:
                        self._pool.submit(self._answer, cid, target, name, args, kwargs)
                elif self._on_message is not None:
                    self._on_message(message)
        except (EOFError, OSError):
            pass
        except RuntimeError:  # the pool was shut down under us: stopping
            pass
        finally:
            self.closed.set()
            self._pool.shutdown(wait=False, cancel_futures=True)
            if self._on_closed is not None:
                self._on_closed()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def close(self) -> None:
        self._conn.close()
        self._pool.shutdown(wait=False, cancel_futures=True)
