"""A bound on request bodies: a body over the limit gets 413 with a message, and is never held whole.

:class:`BodyLimit` is pure ASGI middleware: a ``Content-Length`` over the limit is answered 413 before a
byte of the body is read; a body without one (chunked) is counted as it arrives and refused
(:class:`BodyTooLargeError`, turned into 413 by :mod:`app.api.errors`) the moment it passes the limit.
"""

from __future__ import annotations

from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.errors import BodyTooLargeError, body_too_large_message, error


class BodyLimit:
    """Refuse request bodies over ``max_bytes`` (413)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = _content_length(scope)
        if length is not None and length > self.max_bytes:
            response = error(413, body_too_large_message(self.max_bytes, length), {"Connection": "close"})
            await response(scope, receive, send)
            return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLargeError(body_too_large_message(self.max_bytes, None))
            return message

        await self.app(scope, counted, send)


def _content_length(scope: dict[str, Any]) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None
