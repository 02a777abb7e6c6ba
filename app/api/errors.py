"""Error handling of the REST API: every failure is JSON ``{"detail": "..."}``
naming the field or the reason, with the right status, never a stack trace.

- request bodies with NaN/Infinity (which Python's JSON parser accepts),
  numbers that overflow to inf, or bytes that are not UTF-8 are refused
  before validation (422);
- validation errors (request or raised inside a handler) -> 422, one line
  per problem, ``field.path: message``; no input values echoed;
- ``SessionLimitError`` / ``StoreError`` / ``JobQueueFullError`` / ``PoolBusyError`` -> 503
  (with ``Retry-After``), except a full store (disk full or size limit) -> 507; a ``sqlite3.Error`` that
  escaped a store's own wrapping is read the same way, and ``OSError`` ENOSPC/EDQUOT (a full disk) -> 507,
  so a route that needs to write on a full disk says so, keeps the connection open, and nothing is 500;
  a body over the limit -> 413; work over its budget (``OverBudgetError``) -> 422;
  405 names every method the path takes in ``Allow``;
  ``SessionError`` -> 422 (handlers turn state conflicts into 409);
- responses replace non-finite floats by null (strict JSON).
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
from collections.abc import Callable, Coroutine
from typing import Any

import anyio
from fastapi import FastAPI, Request, Response
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import ValidationError
from pydantic_core import to_json
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.routing import compile_path

from app.lab.admission import PoolBusyError
from app.lab.budget import OverBudgetError
from app.lab.jobs import JobQueueFullError
from app.lab.protocol import SessionError, SessionLimitError
from experiments.store_errors import StoreError, disk_full, store_error

log = logging.getLogger("mmlab.api")


class SafeJSONResponse(JSONResponse):
    """Strict JSON: non-finite floats become null (pydantic-core's encoder, in one pass)."""

    def render(self, content: Any) -> bytes:
        return to_json(content, inf_nan_mode="null")


def error(status: int, detail: str, headers: dict[str, str] | None = None) -> SafeJSONResponse:
    return SafeJSONResponse({"detail": detail}, status_code=status, headers=headers)


OFF_LOOP_BYTES = 64 * 1024
"""Bodies larger than this are parsed in a worker thread, not on the event loop."""


class BodyTooLargeError(ValueError):
    """The request body passed the server's limit (:mod:`app.api.body_limit`)."""


def body_too_large_message(max_bytes: int, length: int | None) -> str:
    size = f" ({length:,} bytes)" if length is not None else ""
    return (f"body: the request body{size} is larger than the server's limit of {max_bytes:,} bytes "
            "(MMLAB_MAX_BODY_KB); send less")


class _NonFinite:
    pass


def _non_finite_path(node: Any, path: tuple[str, ...] = ()) -> tuple[str, ...] | None:
    if isinstance(node, _NonFinite) or (isinstance(node, float) and not math.isfinite(node)):
        return path
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        found = _non_finite_path(value, (*path, str(key)))
        if found is not None:
            return found
    return None


def parse_checked(body: bytes) -> tuple[Any, str | None, bool]:
    """``(data, field, parsed)``: the JSON body, the dotted path of its first NaN/Infinity (or overflowing
    number) or None, and whether it parsed at all (malformed bodies are left to FastAPI to report)."""
    try:
        data = json.loads(body, parse_constant=lambda _: _NonFinite())
    except (ValueError, RecursionError):
        return None, None, False
    path = _non_finite_path(data)
    return data, None if path is None else (".".join(path) or "body"), True


def non_finite_field(body: bytes) -> str | None:
    """Dotted path of the first NaN/Infinity (or overflowing number) in a JSON body, or None."""
    return parse_checked(body)[1]


class FiniteJSONRoute(APIRoute):
    """Route that refuses NaN/Infinity anywhere in a JSON body (422 naming the field)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def checked(request: Request) -> Response:
            if request.method in ("POST", "PUT", "PATCH"):
                body = await request.body()
                if body:
                    try:
                        body.decode("utf-8")
                    except UnicodeDecodeError as exc:
                        return error(422, f"body: malformed JSON (not UTF-8 text at byte {exc.start})")
                    if len(body) > OFF_LOOP_BYTES:
                        data, field, parsed = await anyio.to_thread.run_sync(parse_checked, body)
                    else:
                        data, field, parsed = parse_checked(body)
                    if field is not None:
                        return error(422, f"{field}: must be a finite number (NaN and Infinity are not allowed)")
                    if parsed:
                        request._json = data  # FastAPI's own parse finds it done (no second pass on the loop)
            return await handler(request)

        return checked


def _loc(loc: tuple[Any, ...] | list[Any]) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header") and len(parts) > 1:
        parts = parts[1:]
    return ".".join(parts) or "body"


def describe_errors(errors: list[dict[str, Any]]) -> str:
    """``field.path: message; ...`` without echoing input values."""
    lines = []
    for err in errors[:10]:
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        if err.get("type") == "json_invalid":
            reason = (err.get("ctx") or {}).get("error", "")
            lines.append(f"body: malformed JSON at character {_loc(err.get('loc', ()))}" + (f" ({reason})" if reason else ""))
            continue
        lines.append(f"{_loc(err.get('loc', ()))}: {msg}")
    if len(errors) > 10:
        lines.append(f"... and {len(errors) - 10} more")
    return "; ".join(lines)


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """Every method the API's documented routes take on ``path`` (from its OpenAPI paths, compiled once)."""
    table = getattr(app.state, "method_table", None)
    if table is None:
        table = app.state.method_table = [
            (compile_path(template)[0], {m.upper() for m in operations if m.upper() in _METHODS})
            for template, operations in app.openapi()["paths"].items()]
    return sorted({m for regex, methods in table if regex.match(path) for m in methods})


_METHODS = {"GET", "PUT", "POST", "DELETE", "PATCH", "HEAD", "OPTIONS"}


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers above on ``app``."""

    @app.exception_handler(RequestValidationError)
    async def _request_invalid(request: Request, exc: RequestValidationError) -> Response:
        return error(422, describe_errors(list(exc.errors())))

    @app.exception_handler(ValidationError)
    async def _model_invalid(request: Request, exc: ValidationError) -> Response:
        return error(422, describe_errors(exc.errors()))

    @app.exception_handler(SessionLimitError)
    async def _full(request: Request, exc: SessionLimitError) -> Response:
        return error(503, str(exc), {"Retry-After": "30"})

    @app.exception_handler(SessionError)
    async def _session(request: Request, exc: SessionError) -> Response:
        return error(422, str(exc))

    @app.exception_handler(StoreError)
    async def _store(request: Request, exc: StoreError) -> Response:
        if exc.kind == "full":
            return error(507, f"not saved: {exc}")
        return error(503, f"store unavailable: {exc}", {"Retry-After": "5"})

    @app.exception_handler(sqlite3.Error)
    async def _sqlite(request: Request, exc: sqlite3.Error) -> Response:
        return await _store(request, store_error(exc, "could not write the lab book", request.app.state.settings.db_path))

    @app.exception_handler(OSError)
    async def _os(request: Request, exc: OSError) -> Response:
        if disk_full(exc):
            return error(507, f"not saved: the data folder's disk is full ({exc.strerror}); free disk space")
        log.error("unexpected OS error on %s %s: %s", request.method, request.url.path, exc)
        return error(500, f"internal error (OSError {exc.errno}); the server log has details")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 405:  # Starlette names only the first route of the path: name every route's methods
            allowed = allowed_methods(request.app, request.url.path)
            if allowed:
                return error(405, f"method {request.method} not allowed here; use {', '.join(allowed)}",
                             {"Allow": ", ".join(allowed)})
        return await http_exception_handler(request, exc)

    @app.exception_handler(BodyTooLargeError)
    async def _too_large(request: Request, exc: BodyTooLargeError) -> Response:
        return error(413, str(exc), {"Connection": "close"})

    @app.exception_handler(OverBudgetError)
    async def _over_budget(request: Request, exc: OverBudgetError) -> Response:
        return error(422, str(exc))

    @app.exception_handler(PoolBusyError)
    async def _busy(request: Request, exc: PoolBusyError) -> Response:
        return error(503, str(exc), {"Retry-After": str(exc.retry_after)})

    @app.exception_handler(JobQueueFullError)
    async def _jobs(request: Request, exc: JobQueueFullError) -> Response:
        return error(503, str(exc), {"Retry-After": "10"})

    @app.exception_handler(ClientDisconnect)
    async def _gone(request: Request, exc: ClientDisconnect) -> Response:
        return Response(status_code=400)  # the client left (or was closed for sending too slowly): nobody reads this

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> Response:
        log.error("unexpected error on %s %s: %s: %s", request.method, request.url.path, type(exc).__name__, exc)
        return error(500, f"internal error ({type(exc).__name__}); the server log has details")
