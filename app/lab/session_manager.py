"""The lab's sessions: :class:`SessionManager` creates sessions (with a cap), frees idle ones, and
ticks every running session from one thread."""

from __future__ import annotations

import secrets
import threading
import time
from typing import Any

import numpy as np

from app.lab import heap
from app.lab.protocol import SessionLimitError
from app.lab.run_record import RunWriter
from app.lab.session import LiveSession
from app.lab.store import RunStore
from sim.scenario import Scenario

__all__ = ["SessionLimitError", "SessionManager"]


class SessionManager:
    """Creates, finds and frees sessions; ticks the running ones from one thread."""

    def __init__(self, store: RunStore | None = None, max_sessions: int = 12, idle_timeout: float = 1800.0,
                 tick_hz: float = 100.0) -> None:
        self.store = store
        self.max_sessions = max_sessions
        self.idle_timeout = idle_timeout
        self.tick_hz = tick_hz
        self._sessions: dict[str, LiveSession] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = RunWriter()
        self._building = 0
        self.max_lag = 0.0

    def create(self, scenario: Scenario | None = None, owner: str = "student") -> LiveSession:
        """A new session; its place is reserved under the lock and it is built outside it (the first
        build of a model takes ~0.4 s, and :meth:`get` runs on the API's event loop)."""
        with self._lock:
            self._reap_locked()
            if len(self._sessions) + self._building >= self.max_sessions:
                raise SessionLimitError(
                    f"the lab is full: {self.max_sessions} sessions are open; close one or try again later")
            self._building += 1
        try:
            sid = secrets.token_hex(6)
            session = LiveSession(sid, secrets.token_urlsafe(18), self.store, scenario, owner, self._writer)
        except BaseException:
            with self._lock:
                self._building -= 1
            raise
        with self._lock:
            self._building -= 1
            self._sessions[sid] = session
        heap.settle()
        return session

    def get(self, session_id: str) -> LiveSession | None:
        with self._lock:
            return self._sessions.get(session_id)

    def frames(self, wanted: list[tuple[LiveSession, bool]]) -> list[tuple[bool, dict[str, Any], np.ndarray | None]]:
        """What views draw of sessions each frame: for each (session, plots), (still managed here, its
        snapshot, its plot window when ``plots``)."""
        return [(self.get(s.id) is not None, s.snapshot(), s.plot_window() if plots else None) for s, plots in wanted]

    def list(self) -> list[LiveSession]:
        with self._lock:
            return list(self._sessions.values())

    def delete(self, session_id: str) -> bool:
        with self._lock:
            gone = self._sessions.pop(session_id, None) is not None
        if gone:
            heap.released()
        return gone

    def replace(self, session: Any) -> bool:
        """Put ``session`` where the session with its id is (e.g. the same session on the robots); False if gone."""
        with self._lock:
            if session.id not in self._sessions:
                return False
            self._sessions[session.id] = session
            return True

    def _reap_locked(self) -> None:
        now = time.time()
        for sid, s in list(self._sessions.items()):
            if now - s.last_active > self.idle_timeout:
                del self._sessions[sid]
                heap.released()

    def start(self) -> None:
        """Start the tick thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="mmlab-sessions", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop ticking and save the runs that have finished."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._writer.flush()

    def _loop(self) -> None:
        period = 1.0 / self.tick_hz
        last = time.perf_counter()
        reap_at = time.time() + 60.0
        compact_at = time.time() + 5.0
        while not self._stop.is_set():
            now = time.perf_counter()
            wall_dt = min(now - last, 0.25)
            last = now
            for s in self.list():
                try:
                    s.tick(wall_dt)
                except Exception as exc:  # a broken session must not stop the others
                    with s.lock:
                        s.status = "paused"
                        s.message = f"stopped: {type(exc).__name__}: {exc}"
                self.max_lag = max(self.max_lag, s.lag)
            if time.time() > reap_at:
                with self._lock:
                    self._reap_locked()
                reap_at = time.time() + 60.0
            if time.time() > compact_at:
                if not any(s.status == "running" for s in self.list()):
                    heap.compact()  # a full collection only while no session runs
                compact_at = time.time() + 5.0
            self._stop.wait(max(0.0, period - (time.perf_counter() - now)))
