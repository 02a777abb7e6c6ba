"""The browser console: one LiveSession per browser tab, served by viser.

:func:`attach_console` hooks a :class:`Console` onto a running
``viser.ViserServer``: each connecting tab gets a session from the
SessionManager (or a "lab is full" modal), its own GUI
(:mod:`app.console.gui`) and 3D scene (:mod:`app.console.scene`); closing the tab
deletes the session. One publisher thread pushes scene updates at
``publish_hz`` and the status line and plot windows at ``plot_hz`` to every
tab, and refreshes a tab's widgets when its session was changed elsewhere
(the REST API). The tabs take their plot frames in turn, so each frame
carries about the same work.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import viser

from app.console.gui import SessionGui, build_session_gui, show_lab_full
from app.console.rates import PLOT_HZ, PUBLISH_HZ
from app.console.scene import TARGET_XY, CameraFollower, RobotScene
from app.lab import gc_pauses
from app.lab.labs import LabBook
from app.lab.protocol import SessionLimitError
from app.lab.session import LiveSession

log = logging.getLogger(__name__)


CLASS_POLL_HZ = 1.0
"""How often the console reads the instructor's class settings (freeze, pushed lab)."""

Frame = tuple[bool, dict[str, Any], "np.ndarray | None"]
"""What a tab draws of its session each frame: (still managed, snapshot, plot window or None)."""


class SessionSource(Protocol):
    """Where the console gets its sessions: a :class:`~app.lab.session.SessionManager`, or its stand-in
    in a console process of its own (:class:`~app.console.remote.RemoteManager`)."""

    def create(self, *, owner: str) -> Any: ...

    def get(self, session_id: str) -> Any: ...

    def delete(self, session_id: str) -> bool: ...

    def frames(self, wanted: list[tuple[Any, bool]]) -> list[Frame | None]: ...


@dataclass
class ClientState:
    """What the console keeps for one connected tab."""

    client: viser.ClientHandle
    session: LiveSession | Any
    """The tab's session, or its stand-in when the console runs in a process of its own."""
    gui: SessionGui
    scene: RobotScene
    camera: CameraFollower
    closed: bool = False
    errors: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def publish(self, frame: Frame) -> None:
        """Push one frame of live data to this tab (with a plot window: the status line and the plots too)."""
        alive, snap, window = frame
        with self.lock:
            if self.closed:
                return
            if not alive:
                self.gui.mark_expired()
            # One atomic block: the tab's viser loop is woken once per frame, not once per message.
            with self.client.atomic():
                self.scene.update(snap)
                self.camera.update(snap, bool(self.gui.follow.value))
                if window is not None:
                    self.gui.publish_status(snap)
                    self.gui.publish_plots(window)


class Console:
    """Per-tab sessions, GUIs and scenes, and the thread that keeps them live."""

    def __init__(self, server: viser.ViserServer, manager: SessionSource, *, publish_hz: float = PUBLISH_HZ, plot_hz: float = PLOT_HZ,
                 target_xy: tuple[float, float] | None = TARGET_XY) -> None:
        if not (0.0 < publish_hz <= 120.0 and 0.0 < plot_hz <= publish_hz):
            raise ValueError("publish_hz must be in (0, 120] and plot_hz in (0, publish_hz]")
        self.server = server
        self.manager = manager
        self.publish_hz = publish_hz
        self.plot_hz = plot_hz
        self.target_xy = target_xy
        self.labs = lab_source(manager)
        self._states: dict[int, ClientState] = {}
        self._refused: set[int] = set()
        self._tab_hooks: list[Callable[[ClientState], None]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mmlab-console", daemon=True)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._thread.start()

    # ----- clients ------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self._stop.is_set():
            return
        try:
            session = self.manager.create(owner=f"browser-{client.client_id}")
        except SessionLimitError as exc:
            with self._lock:
                self._refused.add(client.client_id)
            show_lab_full(client, str(exc))
            return
        try:
            client.camera.position = (-0.9, -2.6, 1.6)  # position first: it drags look_at along
            client.camera.look_at = (0.5, -0.2, 0.3)
            scene = RobotScene(client, target_xy=self.target_xy)
            gui = build_session_gui(client, session, self.labs)
        except Exception:
            log.exception("could not build the console for client %s", client.client_id)
            self.manager.delete(session.id)
            raise
        state = ClientState(client, session, gui, scene, CameraFollower(client))
        with self._lock:
            if self._stop.is_set():
                self.manager.delete(session.id)
                return
            self._states[client.client_id] = state
        for hook in list(self._tab_hooks):
            try:
                hook(state)
            except Exception:
                log.exception("extra controls failed for client %s", client.client_id)
        gc_pauses.settle()  # the tab's GUI and scene live as long as the tab: out of the collector's way

    def add_tab_hook(self, hook: Callable[[ClientState], None]) -> None:
        """Run ``hook(state)`` for every tab, those connected now and those to come (extra controls)."""
        self._tab_hooks.append(hook)
        for state in self.clients():
            hook(state)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            state = self._states.pop(client.client_id, None)
            self._refused.discard(client.client_id)
        if state is None:
            return
        with state.lock:
            state.closed = True
        self.manager.delete(state.session.id)
        gc_pauses.released()

    def client_state(self, client_id: int) -> ClientState | None:
        """The console's state for a connected tab (None if unknown or refused)."""
        with self._lock:
            return self._states.get(client_id)

    def clients(self) -> list[ClientState]:
        with self._lock:
            return list(self._states.values())

    def session_ids(self) -> list[str]:
        """The sessions of the connected tabs."""
        return [state.session.id for state in self.clients()]

    def is_refused(self, client_id: int) -> bool:
        """Whether this tab was shown the "lab is full" modal."""
        with self._lock:
            return client_id in self._refused

    # ----- publishing ---------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.publish_hz
        every = max(1, round(self.publish_hz / self.plot_hz))  # frames per plot frame
        frame = failed = 0
        class_every = max(1, round(self.publish_hz / CLASS_POLL_HZ))
        while not self._stop.is_set():
            start = time.monotonic()
            states = self.clients()
            if frame % class_every == 0 and states:
                self._apply_class(states)
            wanted = [(state.session, (frame + state.client.client_id) % every == 0) for state in states]
            try:  # every tab's frame in one call (one trip to the server, for a console in a process of its own)
                frames = self.manager.frames(wanted) if wanted else []
            except Exception:
                failed += 1
                if failed in (1, 100):
                    log.exception("the sessions' frames could not be read")
                frames = [None] * len(states)
            else:
                failed = 0
            for state, data in zip(states, frames, strict=True):
                if data is None:
                    continue
                try:
                    state.publish(data)
                    state.errors = 0
                except Exception:
                    state.errors += 1
                    if state.errors in (1, 100):
                        log.exception("publishing to client %s failed", state.client.client_id)
            frame += 1
            self._stop.wait(max(0.0, period - (time.monotonic() - start)))

    def _apply_class(self, states: list[ClientState]) -> None:
        """The instructor's class settings (frozen controls, a pushed lab) onto every tab: one read a second."""
        try:
            settings = self.labs.class_state()
        except Exception:
            log.debug("class settings not read", exc_info=True)
            return
        for state in states:
            try:
                state.gui.apply_class(settings)
            except Exception:
                log.exception("class settings not applied to client %s", state.client.client_id)

    def stop(self) -> None:
        """Stop publishing and delete the sessions of the connected tabs."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        with self._lock:
            states = list(self._states.values())
            self._states.clear()
        for state in states:
            with state.lock:
                state.closed = True
            self.manager.delete(state.session.id)


def lab_source(manager: Any) -> Any:
    """The labs a console's Lab folders read: the stand-in's over the link, else a book in the manager's store file."""
    remote = getattr(manager, "labs", None)
    if remote is not None:
        return remote
    store = getattr(manager, "store", None)
    return LabBook(None if store is None else store.path)


def attach_console(server: viser.ViserServer, manager: SessionSource, *, publish_hz: float = PUBLISH_HZ,
                   plot_hz: float = PLOT_HZ, target_xy: tuple[float, float] | None = TARGET_XY) -> Console:
    """Serve the console on ``server``: every tab that connects gets its own session."""
    return Console(server, manager, publish_hz=publish_hz, plot_hz=plot_hz, target_xy=target_xy)
