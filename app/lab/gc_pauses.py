"""Keeps Python's cyclic garbage collector from pausing the live sessions.

A full collection walks every tracked object: with a few console tabs open
(their GUI handles, scene nodes, pydantic models) that is over a million
references and 100-200 ms with the GIL held, during which no session ticks.
The long-lived objects are made once, when a tab connects or a session is
created, so they are moved out of the collector's sight then (``gc.freeze``,
after a cheap young-generation collection). What they leave behind when a
tab closes is reclaimed by :func:`compact` at a moment when no session is
running, where a pause costs nothing.
"""

from __future__ import annotations

import gc
import threading

_lock = threading.Lock()
_dirty = False


def settle() -> None:
    """Call after building long-lived objects: collect the young generations, freeze the rest."""
    with _lock:
        gc.collect(1)
        gc.freeze()


def released() -> None:
    """Call after dropping long-lived objects (a tab or a session gone): :func:`compact` has work to do."""
    global _dirty
    with _lock:
        _dirty = True


def compact() -> bool:
    """Reclaim frozen garbage with one full collection (only call it when nothing runs); True if it ran."""
    global _dirty
    with _lock:
        if not _dirty:
            return False
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        _dirty = False
        return True
