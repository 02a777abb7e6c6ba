"""The lab's sessions: :class:`SessionManager` creates sessions (with a cap), frees idle ones, and
ticks every running session from one thread."""

from __future__ import annotations

import secrets
import threading
import time
from typing import Any

import numpy as np

from app.lab import gc_pauses
from app.lab.cpu_share import fair_shares, smoothed
from app.lab.plants.sim_plant import SimPlant
from app.lab.protocol import SessionLimitError
from app.lab.run_record import RunWriter
from app.lab.session import LiveSession
from app.lab.store import RunStore
from sim.scenario import Scenario

__all__ = ["SessionManager"]


class SessionManager:
    """Creates, finds and frees sessions; ticks the running ones from one thread.

    Parameters
    ----------
    store : RunStore or None
        Where finished runs are saved; None: not saved.
    max_sessions : int
        Sessions open at once.
    idle_timeout : float
        A session nobody touched for this long is freed (s).
    tick_hz : float
        Rate of the thread that advances the running sessions (Hz).
    max_per_client : int or None
        Sessions one REST client may hold; None: no cap (the instructor has none).
    instructor_slots : int
        Places of ``max_sessions`` only the instructor may take.
    fresh_timeout : float or None
        A REST session never changed since it was opened is freed after this long (s); None: ``idle_timeout``.
    cpu_share : float
        Share of the tick thread's time the running sessions may compute, split fairly between them (0 to 1).
    """

    def __init__(self, store: RunStore | None = None, max_sessions: int = 12, idle_timeout: float = 1800.0,
                 tick_hz: float = 100.0, *, max_per_client: int | None = None, instructor_slots: int = 0,
                 fresh_timeout: float | None = None, cpu_share: float = 1.0) -> None:
        self.store = store
        self.max_sessions = max_sessions
        self.idle_timeout = idle_timeout
        self.tick_hz = tick_hz
        self.max_per_client = max_per_client
        """Sessions one REST client may hold (None: no cap; the instructor has none)."""
        self.instructor_slots = min(instructor_slots, max_sessions)
        """Places of ``max_sessions`` only the instructor may take."""
        self.fresh_timeout = fresh_timeout
        """A REST session never changed since it was opened is freed after this many s (None: idle_timeout)."""
        self.cpu_share = cpu_share
        """Share of the tick thread's time the running sessions may compute, split fairly between them."""
        self._cost: dict[str, float] = {}
        self._clock = time.perf_counter
        """What a session's tick costs is read on: wall time, so a machine that gives the tick thread less than
        a core (other processes, the GIL) shows as dearer steps and the budget holds in real time."""
        self._building_by: dict[str, int] = {}
        self._sessions: dict[str, LiveSession] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = RunWriter()
        self._building = 0
        self.max_lag = 0.0

    def create(self, scenario: Scenario | None = None, owner: str = "student", client: str | None = None,
               instructor: bool = False) -> LiveSession:
        """A new session; its place is reserved under the lock and it is built outside it (the first
        build of a model takes ~0.4 s, and :meth:`get` runs on the API's event loop).

        ``client`` (a REST caller) is held to ``max_per_client``; only the ``instructor`` may take the last
        ``instructor_slots`` places."""
        with self._lock:
            self._reap_locked()
            self._check_room_locked(client, instructor)
            self._building += 1
            if client is not None:
                self._building_by[client] = self._building_by.get(client, 0) + 1
        session = None
        try:
            session = LiveSession(secrets.token_hex(6), secrets.token_urlsafe(18), self.store, scenario, owner,
                                  self._writer)
            session.client = client
            session.fresh_version = session.version
        finally:
            with self._lock:
                self._building -= 1
                if client is not None:
                    self._building_by[client] -= 1
                    if not self._building_by[client]:
                        del self._building_by[client]
                if session is not None:
                    self._sessions[session.id] = session
        gc_pauses.settle()
        return session

    def _check_room_locked(self, client: str | None, instructor: bool) -> None:
        taken = len(self._sessions) + self._building
        if taken >= self.max_sessions:
            raise SessionLimitError(f"the lab is full: {self.max_sessions} sessions are open; close one or try again later")
        if not instructor and taken >= self.max_sessions - self.instructor_slots:
            raise SessionLimitError(f"the lab is full: {taken} sessions are open and the last {self.instructor_slots} "
                                    "place(s) are kept for the instructor; close one or try again later")
        if client is not None and not instructor and self.max_per_client is not None:
            mine = sum(s.client == client for s in self._sessions.values()) + self._building_by.get(client, 0)
            if mine >= self.max_per_client:
                raise SessionLimitError(f"you already have {mine} sessions open (the limit per client is "
                                        f"{self.max_per_client}); close one (DELETE /sessions/{{id}})")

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
            gc_pauses.released()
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
        fresh = self.idle_timeout if self.fresh_timeout is None else min(self.fresh_timeout, self.idle_timeout)
        for sid, s in list(self._sessions.items()):
            never_used = getattr(s, "client", None) is not None and s.version == getattr(s, "fresh_version", None)
            if now - s.last_active > (fresh if never_used else self.idle_timeout):
                del self._sessions[sid]
                self._cost.pop(sid, None)
                gc_pauses.released()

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

    def _tick_all(self, wall_dt: float) -> None:
        """Tick every session once; the running simulated ones share ``cpu_share * wall_dt`` s of compute
        (:func:`~app.lab.cpu_share.fair_shares` over what each one's due time costs at its measured cost)."""
        sessions = self.list()
        budgeted = [s for s in sessions if isinstance(s.plant, SimPlant) and s.status == "running"]
        demands = [self._cost.get(s.id, 0.0) * (s.plant.due + wall_dt * s.speed) for s in budgeted]
        shares = fair_shares(demands, self.cpu_share * wall_dt)
        held = {s.id: share for s, share, demand in zip(budgeted, shares, demands, strict=True) if demand > share * (1 + 1e-9)}
        for s in sessions:
            cost = self._cost.get(s.id)
            max_steps = None
            if s.id in held and cost:  # only a session asking more than its share is held to it
                max_steps = max(1, int(held[s.id] / cost / s.sim.dt))
            t_sim, t_wall = s.t, self._clock()
            try:
                if max_steps is None:
                    s.tick(wall_dt)
                else:
                    s.tick(wall_dt, max_steps)
            except Exception as exc:  # a broken session must not stop the others
                with s.lock:
                    s.status = "paused"
                    s.message = f"stopped: {type(exc).__name__}: {exc}"
            advanced = s.t - t_sim
            if isinstance(s.plant, SimPlant) and s.status == "running" and advanced > 0:
                self._cost[s.id] = smoothed(cost, (self._clock() - t_wall) / advanced)
            self.max_lag = max(self.max_lag, s.lag)

    def _loop(self) -> None:
        period = 1.0 / self.tick_hz
        last = time.perf_counter()
        reap_at = time.time() + 60.0
        compact_at = time.time() + 5.0
        while not self._stop.is_set():
            now = time.perf_counter()
            wall_dt = min(now - last, 0.25)
            last = now
            self._tick_all(wall_dt)
            if time.time() > reap_at:
                with self._lock:
                    self._reap_locked()
                reap_at = time.time() + min(60.0, (self.fresh_timeout or 240.0) / 4)
            if time.time() > compact_at:
                if not any(s.status == "running" for s in self.list()):
                    gc_pauses.compact()  # a full collection only while no session runs
                compact_at = time.time() + 5.0
            self._stop.wait(max(0.0, period - (time.perf_counter() - now)))
