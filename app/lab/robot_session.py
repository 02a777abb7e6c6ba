"""Live sessions on the robots: the one session class of :mod:`app.lab.session` over the robot plant.

Under ``mmlab serve --hardware ...`` a session (a console tab or a REST
session) can take the robots. :class:`RobotAccess` (one per server)
then puts a :class:`RobotSession` in its place in the SessionManager, with
the same id, secret and results: the console, the REST API and the run store
keep talking to "the session", and its run / pause / reset, gains, controller
and references now drive :class:`~app.lab.plants.robot_plant.RobotPlant`
(:class:`~sim.plants.robot_loop.RobotLoop` through :class:`~sim.plants.lab_robots.LabRobots`).
Releasing the robots (or having them taken over by the instructor, or closing the session)
stops its run and hands the session back to its simulator. What the robots refuse and in which
units their gains are: :func:`~app.lab.plants.robot_plant.robots_policy`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from app.lab.plants.robot_plant import (
    RobotPlant,
    gain_problems,
    hardware_scenario,
)
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from robot.hardware.safety import HardwareBusyError
from sim.plants.lab_robots import LabRobots
from sim.plants.robot_loop import LoopConfig

__all__ = ["RobotAccess", "RobotSession"]

log = logging.getLogger("mmlab.hardware")


class RobotSession(LiveSession):
    """The session ``live`` on the robots: a :class:`~app.lab.session.LiveSession` whose plant is
    :class:`~app.lab.plants.robot_plant.RobotPlant`, plus what only the robots have (holding them,
    the e-stop, leaving them).

    Args:
        live: the simulated session it stands in for (id, secret, owner, store and results are shared).
        service: the robots.
        hub: the coordinator that made it (asked whether this session still holds the robots).
    """

    def __init__(self, live: LiveSession, service: LabRobots, hub: RobotAccess) -> None:
        self.live = live
        self.service = service
        self.hub = hub
        self.holder = f"session:{live.id}"
        self.rate_hz = hub.rate_hz
        plant = RobotPlant(service, self.rate_hz, self.holder)
        super().__init__(live.id, live.secret, live.store, hardware_scenario(live.scenario, self.rate_hz), live.owner,
                         None, plant)
        self.robot = plant
        self.created = live.created
        self.results = live.results
        self.version = live.version + 1
        self.message = "on the robots: gains in hardware units"

    @property
    def holds(self) -> bool:
        """Whether this session still holds the robots."""
        return self.robot.holds

    def gain_warning(self) -> str:
        """Empty when the robots' loop holds the gains, else why not (for the console's warning line)."""
        spec = self.scenario.controller
        return "; ".join(gain_problems(spec.kind, dict(spec.gains), self.rate_hz))

    def estop(self) -> None:
        """Emergency stop: base stopped, arm frozen at once (any session may)."""
        self.hub.estop()

    def end(self, reason: str) -> None:
        """Stop a run of this session (its result is stored) before the robots go elsewhere."""
        with self.lock:
            if self.status == "running":
                self.pause()
            self.message = reason
            self._touch()


class RobotAccess:
    """Which session drives the robots: take, release, instructor takeover, e-stop.

    Keeps the SessionManager (and, through :meth:`on_swap` listeners, the console) pointing at the
    right object for each session id, and hands a session back to its simulator when it leaves
    the robots, is closed or loses them. One per server.
    """

    def __init__(self, service: LabRobots, manager: SessionManager, watch_period: float = 0.5) -> None:
        self.service = service
        self.manager = manager
        self.rate_hz = float((getattr(service, "config", None) or LoopConfig()).rate_hz)
        """The robots' loop rate, Hz."""
        self.watch_period = watch_period
        self._lock = threading.RLock()
        self.current: RobotSession | None = None
        self._listeners: list[Callable[[str, Any], None]] = []
        self.stopping = threading.Event()
        """Set when the server stops (helpers that keep views live end with it)."""
        self._thread: threading.Thread | None = None

    def on_swap(self, listener: Callable[[str, Any], None]) -> None:
        """Call ``listener(session_id, new_session_object)`` whenever a session moves on or off the robots."""
        self._listeners.append(listener)

    def _notify(self, swaps: list[tuple[str, Any]]) -> None:
        for sid, session in swaps:
            for listener in list(self._listeners):
                try:
                    listener(sid, session)
                except Exception:
                    log.exception("hardware swap listener failed")

    # ----- take / release ------------------------------------------------------------------------------
    def take(self, session_id: str, *, instructor: bool = False) -> RobotSession:
        """Put session ``session_id`` on the robots; taking them from another holder needs ``instructor``."""
        swaps: list[tuple[str, Any]] = []
        try:
            with self._lock:
                session = self.manager.get(session_id)
                if session is None:
                    raise KeyError(session_id)
                holder = f"session:{session_id}"
                if isinstance(session, RobotSession) and session.holds:
                    return session
                other = self.service.lock.holder
                if other not in (None, holder) and not instructor:
                    raise HardwareBusyError(f"the robots are held by {other!r}; taking them over needs the instructor token")
                if self.current is not None and self.current.id != session_id:
                    swaps.append(self._hand_back(self.current, f"the instructor gave the robots to session {session_id}"))
                elif other not in (None, holder):  # held outside a session (instructor scripts)
                    self._stop_holder(other)
                self.service.lock.claim(holder, instructor=instructor)
                live = session.live if isinstance(session, RobotSession) else session
                live.pause()
                hw = RobotSession(live, self.service, self)
                if not self.manager.replace(hw):
                    self.service.lock.release(holder)
                    raise KeyError(session_id)
                self.current = hw
                swaps.append((session_id, hw))
                log.info("session %s took the robots", session_id)
                return hw
        finally:
            self._notify(swaps)

    def release(self, session_id: str) -> Any:
        """Take session ``session_id`` off the robots (its run stopped and stored); returns the simulated session."""
        swaps: list[tuple[str, Any]] = []
        try:
            with self._lock:
                session = self.manager.get(session_id)
                if not isinstance(session, RobotSession):
                    if session is None:
                        raise KeyError(session_id)
                    return session
                swaps.append(self._hand_back(session, "released the robots; back on the simulator"))
                return swaps[-1][1]
        finally:
            self._notify(swaps)

    def claim_for(self, holder: str, *, instructor: bool = False) -> None:
        """Take the robots for a holder that is not a session (the instructor's scripts)."""
        swaps: list[tuple[str, Any]] = []
        try:
            with self._lock:
                other = self.service.lock.holder
                if other not in (None, holder) and not instructor:
                    raise HardwareBusyError(f"the robots are held by {other!r}; taking them over needs the instructor token")
                if self.current is not None:
                    swaps.append(self._hand_back(self.current, f"the robots were taken over by {holder}"))
                elif other not in (None, holder):
                    self._stop_holder(other)
                self.service.lock.claim(holder, instructor=instructor)
        finally:
            self._notify(swaps)

    def _stop_holder(self, holder: str) -> None:
        b = getattr(self.service, "backend", None)
        if b is not None and b.running and b.holder == holder:
            b.stop()

    def _hand_back(self, hw: RobotSession, reason: str) -> tuple[str, Any]:
        """(lock held) Stop ``hw``'s run, release the robots, put its simulated session back."""
        hw.end(reason)
        self.service.lock.release(hw.holder)
        live = hw.live
        live.version = max(live.version, hw.version) + 1
        live.message = reason
        replaced = self.manager.replace(live)
        if self.current is hw:
            self.current = None
        log.info("session %s left the robots: %s", hw.id, reason)
        return (hw.id, live if replaced else None)

    # ----- safety -----------------------------------------------------------------------------------------------
    def estop(self) -> None:
        """Emergency stop now (base stopped, arm frozen), whoever holds the robots; then record it."""
        self.service.estop()
        b = getattr(self.service, "backend", None)
        if b is not None:
            b.wait(0.5)  # the loop ends within a period; the commands above are already out
        hw = self.current
        if hw is not None:
            with hw.lock:
                hw._collect(0.0)
                hw.message = "EMERGENCY STOP: base stopped, arm frozen; reset to run again"
                hw._touch()

    def status(self) -> dict[str, Any]:
        """The service's status and which session drives the robots."""
        out = self.service.status()
        hw = self.current
        out["session"] = hw.id if hw is not None and hw.holds else None
        return out

    # ----- upkeep -------------------------------------------------------------------------------------------------
    def check(self) -> None:
        """Hand the robots back when their session was closed, or lost them to another holder."""
        swaps: list[tuple[str, Any]] = []
        try:
            with self._lock:
                hw = self.current
                if hw is None:
                    return
                if self.manager.get(hw.id) is not hw:
                    hw.end("the session was closed")
                    self.service.lock.release(hw.holder)
                    self.current = None
                    log.info("session %s was closed: the robots are free", hw.id)
                elif not hw.holds:
                    swaps.append(self._hand_back(hw, f"the robots were taken over by {self.service.lock.holder}"))
        finally:
            self._notify(swaps)

    def start(self) -> None:
        """Start the upkeep thread."""
        if self._thread is not None:
            return
        self.stopping.clear()
        self._thread = threading.Thread(target=self._watch, name="mmlab-hw-sessions", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self.stopping.wait(self.watch_period):
            try:
                self.check()
            except Exception:
                log.exception("hardware session upkeep failed")

    def stop(self) -> None:
        """Stop the upkeep thread and hand the robots' session back (its run stopped and stored)."""
        self.stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            if self.current is not None:
                self._hand_back(self.current, "the server is stopping")
