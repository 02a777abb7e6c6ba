"""The console's robot controls (``mmlab serve --hardware ...``): take / release the robots, E-STOP.

Every tab gets a "Robots" folder under its status line. "Take the robots"
puts the tab's session on them (:meth:`~app.lab.robot_session.RobotAccess.take`;
with the instructor token typed in, from another holder too); from then on the
tab's run / pause / reset, controller, gains and references drive the robots
and the gains read in hardware units. "Release" hands the session back to its
simulator. E-STOP is on every tab, whoever holds the robots, and acts at once.

When a session moves on or off the robots (from this tab, another tab or the
REST API), the tab is pointed at the session's new object and its widgets
refresh; its stability warning then checks the robots' 25 Hz loop instead of
the simulator's.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Callable
from typing import Any

from app.console.forms import InputError
from app.console.tabs import ClientState, Console
from app.lab.plants.robot_plant import GAIN_UNITS, family, hardware_gains
from app.lab.protocol import SessionError
from app.lab.robot_session import RobotAccess, RobotSession
from robot.hardware.safety import HardwareBusyError

log = logging.getLogger(__name__)

REFRESH_S = 0.25
"""Period of the robots' status line, s."""


def _units_markdown(kind: str, rate_hz: float) -> str:
    kp, kd = GAIN_UNITS[family(kind)]
    what = "velocity setpoint per axis" if family(kind) == "pd" else "e″ + Kd e′ + Kp e = 0 through the robots' servos"
    return f"Gains on the robots ({rate_hz:g} Hz loop): {what}; **Kp in {kp}, Kd in {kd}**."


class HardwareControls:
    """The "Robots" folder of one tab."""

    def __init__(self, state: ClientState, hub: RobotAccess, instructor_token: str | None) -> None:
        self.state = state
        self.hub = hub
        self._token = instructor_token
        self._text = ""
        gui = state.client.gui
        order = getattr(state.gui.message_md, "order", None)
        with gui.add_folder("Robots", order=None if order is None else order + 0.5):
            self.status_md = gui.add_markdown("…")
            self.take_button = gui.add_button("Take the robots", hint="this tab's runs then drive the Katana and the Pioneer")
            self.release_button = gui.add_button("Release the robots", color="gray", hint="back to the simulator")
            self.estop_button = gui.add_button("E-STOP", color="red", hint="base stopped, arm frozen, now")
            self.gains_button = gui.add_button("Hardware gains for this controller", color="gray")
            self.token = gui.add_text("Instructor token", "", hint="only to take the robots from someone else")
            self.units_md = gui.add_markdown("")
        self.take_button.on_click(self._guarded(self._on_take))
        self.release_button.on_click(self._guarded(self._on_release))
        self.gains_button.on_click(self._guarded(self._on_gains))
        self.estop_button.on_click(lambda _event: self._on_estop())
        self.update()

    # ----- actions ---------------------------------------------------------------------------
    def _guarded(self, action: Callable[[], None]) -> Callable[[Any], None]:
        def handle(_event: Any) -> None:
            gui = self.state.gui
            with gui.lock:
                try:
                    action()
                except (SessionError, HardwareBusyError, InputError, ValueError) as exc:
                    gui.say(f"Refused: {exc}", error=True)
                except KeyError:
                    gui.say("Refused: this session has ended; reload the page", error=True)
                except Exception as exc:
                    log.exception("robot control failed")
                    gui.say(f"Could not do that ({type(exc).__name__}: {exc})", error=True)
            self.update()

        return handle

    def _on_take(self) -> None:
        typed = str(self.token.value or "")
        instructor = bool(typed) and self._token is not None and secrets.compare_digest(typed.encode(), self._token.encode())
        if typed and not instructor:
            self.token.value = ""
            raise InputError("the instructor token is not valid")
        self.hub.take(self.state.session.id, instructor=instructor)
        self.token.value = ""
        self.state.gui.refresh()
        self.state.gui.say("You drive the robots: Run starts a run from where they stand; gains are in hardware units.")

    def _on_release(self) -> None:
        if not isinstance(self.state.session, RobotSession):
            raise InputError("this tab does not hold the robots")
        self.hub.release(self.state.session.id)
        self.state.gui.refresh()
        self.state.gui.say("Released the robots: back on the simulator.")

    def _on_gains(self) -> None:
        session = self.state.session
        if not isinstance(session, RobotSession):
            raise InputError("take the robots first")
        session.set_gains(hardware_gains(session.scenario.controller.kind, session.scenario.model))
        self.state.gui.refresh()
        self.state.gui.say("Loaded the hardware gains.")

    def _on_estop(self) -> None:
        """No lock: an e-stop never waits for another control."""
        try:
            self.hub.estop()
        except Exception as exc:
            log.exception("e-stop failed")
            self.state.gui.say(f"E-STOP could not reach the robots ({type(exc).__name__}: {exc})", error=True)
            return
        self.state.gui.say("EMERGENCY STOP sent: base stopped, arm frozen. Reset the session on the robots to run again.",
                           error=True)
        self.update()

    # ----- views -------------------------------------------------------------------------------
    def update(self) -> None:
        """Refresh the status line and which buttons apply."""
        session = self.state.session
        service = self.hub.service
        holder = service.lock.holder
        mine = isinstance(session, RobotSession) and session.holds
        b = service.backend
        parts = [f"**{'this tab drives the robots' if mine else 'robots free' if holder is None else 'robots held'}**"
                 + ("" if mine or holder is None else f" by {holder}")]
        if b is not None:
            parts.append(f"last run: {b.status}")
            stats = b.loop_stats()
            if stats["samples"]:
                parts.append(f"{stats['rate_hz']:.1f} Hz")
            if b.fault is not None:
                parts.append(f"fault: {b.fault.kind}")
        text = " · ".join(parts)
        units = _units_markdown(session.scenario.controller.kind, service.config.rate_hz) if mine else ""
        if text != self._text:
            self.status_md.content = text
            self._text = text
        if self.units_md.content != units:
            self.units_md.content = units
        if self.take_button.disabled != mine:
            self.take_button.disabled = mine
        if self.release_button.disabled == mine:
            self.release_button.disabled = not mine
        if self.gains_button.disabled == mine:
            self.gains_button.disabled = not mine


def _hardware_warning(gui: Any) -> None:
    """A tab on the robots: the warning line checks the robots' loop, not the simulator's."""
    session = gui.session
    text = session.gain_warning() if isinstance(session, RobotSession) else ""
    gui.warning_md.content = f"⚠️ **The robots' loop cannot hold these gains.** {text}" if text else ""
    gui.warning_md.visible = bool(text)


def rebind(state: ClientState, session: Any) -> None:
    """Point a tab at the object its session now is (on or off the robots); its widgets refresh next frame."""
    gui = state.gui
    state.session = session
    gui.session = session
    tuning = getattr(gui, "tuning", None)
    if tuning is not None and hasattr(tuning, "session"):
        tuning.session = session
    if isinstance(session, RobotSession):
        gui.update_warning = lambda: _hardware_warning(gui)
    else:
        gui.__dict__.pop("update_warning", None)
    gui.seen_version = -1


class HardwareConsole:
    """The robot controls of every tab of a console, kept live."""

    def __init__(self, console: Console, hub: RobotAccess, instructor_token: str | None = None) -> None:
        self.console = console
        self.hub = hub
        self.instructor_token = instructor_token
        self._controls: dict[int, HardwareControls] = {}
        self._lock = threading.Lock()
        hub.on_swap(self._on_swap)
        console.add_tab_hook(self._add)
        self._thread = threading.Thread(target=self._loop, name="mmlab-console-robots", daemon=True)
        self._thread.start()

    def _add(self, state: ClientState) -> None:
        controls = HardwareControls(state, self.hub, self.instructor_token)
        with self._lock:
            self._controls[state.client.client_id] = controls

    def controls(self, client_id: int) -> HardwareControls | None:
        with self._lock:
            return self._controls.get(client_id)

    def _on_swap(self, session_id: str, session: Any) -> None:
        for state in self.console.clients():
            if state.session.id == session_id and session is not None:
                rebind(state, session)
                c = self.controls(state.client.client_id)
                if c is not None:
                    c.update()

    def _loop(self) -> None:
        while not self.hub.stopping.wait(REFRESH_S):
            with self._lock:
                items = list(self._controls.items())
            for client_id, c in items:
                if c.state.closed:
                    with self._lock:
                        self._controls.pop(client_id, None)
                    continue
                try:
                    c.update()
                except Exception:
                    log.debug("robot status of client %s not updated", client_id, exc_info=True)


def attach_hardware_controls(console: Console, hub: RobotAccess, instructor_token: str | None = None) -> HardwareConsole:
    """Give every tab of ``console`` the robot controls of ``hub``."""
    return HardwareConsole(console, hub, instructor_token)
