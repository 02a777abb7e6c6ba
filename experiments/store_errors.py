"""Errors of the SQLite stores (runs, sweeps), saying in words why a read or write failed.

SQLite's two common failures in a lab are another connection holding the
write lock (``SQLITE_BUSY``/``SQLITE_LOCKED``, after the busy timeout) and a
full disk or size limit (``SQLITE_FULL``). :func:`store_error` turns a
``sqlite3.Error`` into a :class:`StoreError` whose ``kind`` is ``"locked"``,
``"full"`` or ``"other"`` and whose message names the file and what to do.
"""

from __future__ import annotations

import errno
import sqlite3
from pathlib import Path
from typing import Literal

StoreProblem = Literal["locked", "full", "other"]

_BUSY_CODES = {5, 6}  # SQLITE_BUSY, SQLITE_LOCKED (primary codes)
_FULL_CODE = 13  # SQLITE_FULL


class StoreError(RuntimeError):
    """A store cannot be read or written; ``kind`` is ``"locked"``, ``"full"`` or ``"other"``."""

    def __init__(self, message: str, kind: StoreProblem = "other") -> None:
        super().__init__(message)
        self.kind: StoreProblem = kind


def problem_of(exc: sqlite3.Error) -> StoreProblem:
    """Which failure ``exc`` is, from its SQLite error code (or its message on older Pythons)."""
    code = getattr(exc, "sqlite_errorcode", None)
    if isinstance(code, int):
        primary = code & 0xFF
        if primary in _BUSY_CODES:
            return "locked"
        if primary == _FULL_CODE:
            return "full"
    text = str(exc).lower()
    if "locked" in text or "busy" in text:
        return "locked"
    if "full" in text:
        return "full"
    return "other"


def store_error(exc: sqlite3.Error, action: str, path: str | Path, waited_s: float | None = None) -> StoreError:
    """A :class:`StoreError` for ``exc`` raised while ``action`` (e.g. "could not save the run") on the file ``path``.

    ``waited_s``: the busy timeout (s), quoted in the locked message.
    """
    kind = problem_of(exc)
    if kind == "locked":
        waited = f" (waited {waited_s:g} s)" if waited_s is not None else ""
        message = f"{action}: {path} is locked by another connection{waited}; try again shortly"
    elif kind == "full":
        message = f"{action}: {path} is full ({exc}); free disk space or raise the store's size limit"
    else:
        message = f"{action} ({path}): {exc}"
    return StoreError(message, kind)


FULL_DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
"""``OSError`` numbers of a full disk (no space left, quota exceeded)."""


def disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is an ``OSError`` of a full disk."""
    return isinstance(exc, OSError) and exc.errno in FULL_DISK_ERRNOS
