"""One piece of a tab's work on a thread of its own (a sweep, an identification), so its button returns at once."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class BackgroundWork:
    """A panel's one background thread: start it, ask whether it still runs, wait for it."""

    _thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the current work; True once none is running."""
        if self._thread is not None:
            self._thread.join(timeout)
        return not self.running

    def _start(self, target: Callable[..., None], args: tuple[Any, ...], name: str) -> None:
        """Run ``target(*args)`` on a daemon thread named ``name``."""
        self._thread = threading.Thread(target=target, args=args, daemon=True, name=name)
        self._thread.start()
