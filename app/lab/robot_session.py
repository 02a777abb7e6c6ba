"""Live sessions on the robots: the session interface of :mod:`app.lab.session`, driven by the hardware.

Under ``mmlab serve --hardware ...`` a session (a console tab or a REST
session) can take the robots. :class:`RobotAccess` (one per server)
then puts a :class:`RobotSession` in its place in the SessionManager, with
the same id, secret and results: the console, the REST API and the run store
keep talking to "the session", and its run / pause / reset, gains, controller
and references now drive :class:`~sim.plants.robot_loop.RobotLoop`
through :class:`~sim.plants.lab_robots.LabRobots`. Releasing the
robots (or having them taken over by the instructor, or closing the session)
stops its run and hands the session back to its simulator.

Differences from a simulated session, all refused with a message rather than
ignored: the robots run in real time (speed 1x, no ``advance``), take no
simulated disturbances or sensor noise, and do not run the model checks.
Gains are in hardware units (:data:`~sim.plants.robot_gains.HARDWARE_GAINS`:
PD, a velocity setpoint per axis, Kp in 1/s and Kd dimensionless; CTP,
``e'' + Kd e' + Kp e = 0``, Kp in 1/s² and Kd in 1/s) and are checked
against the 25 Hz loop (:func:`~sim.plants.robot_gains.hardware_loop_radius`).
A run that ends (finished, stopped by pause, faulted, e-stopped) becomes a
Trace in the run store, the trace kept up to the fault.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from app.lab.protocol import PlantPolicy, SessionError, merged_gains
from app.lab.session import MAX_RUN_S, LiveSession, SessionManager
from app.lab.store import StoreError
from robot.hardware.errors import HardwareError
from robot.hardware.safety import HardwareBusyError
from sim.axes import ACTUATORS, AXES
from sim.metrics import axis_metrics, itae_increment
from sim.plants.lab_robots import LabRobots
from sim.plants.robot_gains import HARDWARE_GAINS, hardware_loop_radius
from sim.plants.robot_loop import LoopConfig
from sim.scenario import ControllerSpec, DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import trace_from_samples
from sim.trace import Trace

log = logging.getLogger("mmlab.hardware")

PLOT_WINDOW_S = 10.0
"""Length of the live plots' window, s (every loop sample is kept: 25 Hz is below the plots' rate)."""
TRAIL_POINTS = 400
"""Base positions kept for the scene's trail."""

ENDED = ("finished", "stopped", "faulted", "estopped")
"""Statuses of a hardware run that has ended (reset to run again)."""

GAIN_UNITS = {"pd": ("1/s", "-"), "ctp": ("1/s²", "1/s")}
"""(Kp, Kd) units on the robots per controller family."""


def family(kind: str) -> str:
    """``pd`` or ``ctp`` (the gain table a controller kind uses on the robots)."""
    return "pd" if kind in ("pd", "none") else "ctp"


def hardware_gains(kind: str, model: str) -> dict[str, dict[str, float]]:
    """The default hardware gains of ``kind`` for the axes of ``model``."""
    return {a: {"kp": kp, "kd": kd} for a, (kp, kd) in HARDWARE_GAINS[family(kind)].items() if a in AXES[model]}


def gain_problems(kind: str, gains: dict[str, Gains], rate_hz: float) -> list[str]:
    """Why the robots' loop cannot hold these gains (empty: it can), one line per axis."""
    out = []
    fam = family(kind)
    kp_unit, kd_unit = GAIN_UNITS[fam]
    for axis, g in gains.items():
        radius = hardware_loop_radius(fam, g.kp, g.kd, rate_hz)
        if radius > 1.0 + 1e-9:
            out.append(f"{axis}: Kp = {g.kp:g} {kp_unit}, Kd = {g.kd:g} {kd_unit} make the {rate_hz:g} Hz loop on the "
                       f"robots unstable (spectral radius {radius:.2f} > 1)")
    return out


def robots_policy(rate_hz: float) -> PlantPolicy:
    """What the robots allow: real time only, their own sensors, no simulated disturbances or model
    checks; gains in hardware units (:data:`GAIN_UNITS`) that the ``rate_hz`` loop holds."""
    return PlantPolicy(
        "robots", real_time_only=True, disturbances=False, sensor_changes=False, model_checks=False,
        gain_units=lambda kind: GAIN_UNITS[family(kind)],
        gain_problems=lambda kind, gains: gain_problems(kind, gains, rate_hz),
        refusals={"speed": "speed: the robots run in real time (1x)",
                  "sensor": "sensor: the robots measure with their own encoders (no simulated noise)",
                  "disturbances": "disturbances cannot be applied to the real robots",
                  "model_checks": "the model checks run on the simulator: release the robots first"})


OPEN_LOOP_REFUSED = "controller: the robots need feedback (PD or CTP); open loop would drive the arm along the model's free fall"


def hardware_scenario(scenario: Scenario, rate_hz: float) -> Scenario:
    """The simulator's scenario as a run on the robots: the same model, controller kind (open loop
    becomes PD) and references, the hardware gains of that controller, no disturbances, the robots'
    own sensors, the loop's rate."""
    data = scenario.model_dump()
    kind = "pd" if scenario.controller.kind == "none" else scenario.controller.kind
    data["controller"] = {**data["controller"], "kind": kind, "gains": hardware_gains(kind, scenario.model)}
    data["disturbances"] = []
    data["sensor"] = SensorSpec().model_dump()
    data["timing"] = {**data["timing"], "control": "discrete", "rate_hz": rate_hz,
                      "duration": min(scenario.timing.duration, MAX_RUN_S)}
    return Scenario.model_validate(data)


class RobotSession:
    """A session whose runs drive the robots; the public surface of :class:`~app.lab.session.LiveSession`.

    Args:
        live: the simulated session it stands in for (id, secret, owner, store and results are shared).
        service: the robots.
        hub: the coordinator that made it (asked whether this session still holds the robots).
    """

    actions_block = True
    """Its actions may wait on the robots (pause waits for the loop to stop, reset may reconnect):
    the API runs them in worker threads, never on its event loop."""

    def __init__(self, live: LiveSession, service: LabRobots, hub: RobotAccess) -> None:
        self.live = live
        self.service = service
        self.hub = hub
        self.id, self.secret, self.owner, self.store = live.id, live.secret, live.owner, live.store
        self.created = live.created
        self.results = live.results
        self.holder = f"session:{live.id}"
        self.lock = threading.RLock()
        self.last_active = time.time()
        self.version = live.version + 1
        self.speed = 1.0
        self.lag = 0.0
        self.test_name: str | None = None
        self.message = "on the robots: gains in hardware units"
        self._on_finish: list[Callable[[Any, dict[str, Any]], None]] = []
        self._refresh_pending = False
        self.rate_hz = hub.rate_hz
        self.policy = robots_policy(self.rate_hz)
        self.scenario = hardware_scenario(live.scenario, self.rate_hz)
        self._clear()

    # ----- state of the current run ---------------------------------------------------
    def _clear(self) -> None:
        self.status = "ready"
        self._active = False
        self._taken = 0
        self._trace: Trace | None = None
        self._t = 0.0
        self._t_fail: float | None = None
        self._events: list[dict[str, Any]] = []
        n = len(self.axes)
        self._plot: deque[np.ndarray] = deque(maxlen=int(PLOT_WINDOW_S * self.rate_hz) + 1)
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self._itae = np.zeros(n)
        self._seam: tuple[np.ndarray, np.ndarray] | None = None
        self._last: dict[str, np.ndarray] | None = None
        self._stats: tuple[tuple[int, str], dict[str, Any] | None] = ((-1, ""), None)

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.scenario.model]

    @property
    def t(self) -> float:
        """Run time of the last sample, s."""
        return self._t

    @property
    def t_fail(self) -> float | None:
        return self._t_fail

    @property
    def holds(self) -> bool:
        """Whether this session still holds the robots."""
        return self.service.lock.holder == self.holder

    def _touch(self, refresh_views: bool = False) -> None:
        self.version += 1
        self.last_active = time.time()
        if refresh_views:
            self._refresh_pending = True

    def _event(self, kind: str, **data: Any) -> None:
        self._events.append({"t": float(self._t), "kind": kind, **data})

    def _backend(self) -> Any:
        b = getattr(self.service, "backend", None)
        return b if self._active and b is not None else None

    def _require_holder(self) -> None:
        if not self.holds:
            raise SessionError(f"session {self.id} does not hold the robots any more (holder: {self.service.lock.holder})")

    # ----- configuration ------------------------------------------------------------------
    def load(self, scenario: Scenario, test_name: str | None = None) -> None:
        """Replace the configuration (gains in hardware units) and reset."""
        if test_name is not None:
            self.policy.refuse("model_checks")
        if scenario.timing.duration > MAX_RUN_S:
            raise SessionError(f"timing.duration: a live run lasts at most {MAX_RUN_S:.0f} s")
        if scenario.disturbances:
            raise SessionError("disturbances: the real robots take no simulated disturbances")
        if scenario.controller.kind == "none":
            raise SessionError(OPEN_LOOP_REFUSED)
        self.policy.check_gains(scenario.controller.kind, dict(scenario.controller.gains))
        with self.lock:
            if self.status == "running":
                raise SessionError("a run is in progress on the robots: pause (stop) it first")
            timing = {**scenario.timing.model_dump(), "control": "discrete", "rate_hz": self.rate_hz}
            self.scenario = Scenario.model_validate({**scenario.model_dump(), "timing": timing})
            self._clear()
            self._touch()

    def reset(self) -> None:
        """Back to ready: stops a run, clears the live data; after a fault or an e-stop reconnects the robots."""
        with self.lock:
            if self.status == "running":
                self.pause()
            needs_recovery = self.status in ("faulted", "estopped")
            self._clear()
            self.message = "ready"
            if needs_recovery and self.holds:
                try:
                    again = self.service.recover()
                except (HardwareError, OSError, RuntimeError, TimeoutError) as exc:
                    self.status = "faulted"
                    self.message = f"the robots could not be reconnected: {exc}"
                else:
                    self.message = "ready; reconnected " + ", ".join(again) if again else "ready; motors on again"
            self._touch()

    def set_controller(self, kind: str) -> None:
        """Switch the controller; a change of family (PD <-> CTP) loads that family's hardware gains."""
        if kind == "none":
            raise SessionError(OPEN_LOOP_REFUSED)
        with self.lock:
            old = self.scenario.controller
            gains = {a: g.model_dump() for a, g in old.gains.items()}
            if family(kind) != family(old.kind):
                gains = hardware_gains(kind, self.scenario.model)
            spec = ControllerSpec.model_validate({**old.model_dump(), "kind": kind, "gains": gains})
            b = self._backend()
            if b is not None and b.running:
                b.set_controller(spec)
            self.scenario = self.scenario.model_copy(update={"controller": spec})
            self._event("controller", controller=kind)
            if family(kind) != family(old.kind):
                kp_unit, kd_unit = GAIN_UNITS[family(kind)]
                self.message = f"{kind}: hardware gains loaded (Kp in {kp_unit}, Kd in {kd_unit})"
            self._touch(refresh_views=family(kind) != family(old.kind))

    def set_gains(self, gains: dict[str, Gains | dict[str, float]]) -> None:
        """Change the gains of some axes (hardware units; refused if the robots' loop cannot hold them)."""
        with self.lock:
            parsed, controller = merged_gains(self.scenario, self.axes, gains)
            self.policy.check_gains(self.scenario.controller.kind, parsed)
            spec = ControllerSpec.model_validate(controller)
            self.scenario = self.scenario.model_copy(update={"controller": spec})
            b = self._backend()
            if b is not None and b.running:
                for a, g in parsed.items():
                    b.set_gains(a, g.kp, g.kd)
            self._event("gains", gains={a: g.model_dump() for a, g in parsed.items()})
            self._touch()

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        """Replace one axis's reference (its times are run times, s)."""
        with self.lock:
            if axis not in self.axes:
                raise SessionError(f"reference: unknown axis '{axis}' for model '{self.scenario.model}'")
            self.scenario = self.scenario.model_copy(update={"reference": {**self.scenario.reference, axis: spec}})
            b = self._backend()
            if b is not None and b.running:
                b.set_reference(axis, spec)
            self._event("reference", axis=axis, spec=spec.model_dump())
            self._touch()

    def set_sensor(self, spec: SensorSpec) -> None:
        self.policy.refuse("sensor")

    def set_speed(self, speed: float) -> None:
        if speed != 1.0:
            self.policy.refuse("speed")

    def apply_disturbance(self, spec: DisturbanceSpec, start_in: float = 0.0) -> DisturbanceSpec:
        self.policy.refuse("disturbances")
        raise AssertionError("unreachable")

    def start_test(self, name: str) -> None:
        self.policy.refuse("model_checks")

    def stability(self) -> dict[str, Any]:
        """Whether the robots' loop holds the current gains (:func:`~sim.plants.robot_gains.hardware_loop_radius`)."""
        with self.lock:
            spec = self.scenario.controller
            rate = self.rate_hz
            out: dict[str, Any] = {"controller": spec.kind, "control": "discrete", "rate_hz": rate}
            if spec.kind == "none":
                return {**out, "applicable": False, "stable": None, "spectral_radius": None,
                        "message": "no feedback controller: nothing to check"}
            radius = max((hardware_loop_radius(family(spec.kind), g.kp, g.kd, rate) for g in spec.gains.values()), default=0.0)
            problems = gain_problems(spec.kind, dict(spec.gains), rate)
        message = "; ".join(problems) if problems else f"the {rate:g} Hz loop on the robots holds these gains"
        return {**out, "applicable": True, "stable": not problems, "spectral_radius": radius, "message": message}

    def gain_warning(self) -> str:
        """Empty when the robots' loop holds the gains, else why not (for the console's warning line)."""
        spec = self.scenario.controller
        return "; ".join(gain_problems(spec.kind, dict(spec.gains), self.rate_hz))

    # ----- running --------------------------------------------------------------------------
    def run(self) -> None:
        """Start a run on the robots from where they stand."""
        with self.lock:
            if self.status == "running":
                return
            if self.status in ENDED:
                raise SessionError(f"the run has {'been ' if self.status == 'stopped' else ''}{self.status}; "
                                   "reset the session to run again")
            self._require_holder()
            try:
                self.service.run(self.holder, self.scenario)
            except HardwareBusyError as exc:
                raise SessionError(str(exc)) from None
            except (HardwareError, RuntimeError, ValueError, TimeoutError, OSError) as exc:
                raise SessionError(f"the robots could not start: {exc}") from None
            self._active = True
            self._taken = 0
            self.status = "running"
            self.message = "running on the robots"
            self._touch()

    def pause(self) -> None:
        """Stop the run: base stopped, arm frozen (the run ends; reset to run again)."""
        with self.lock:
            b = self._backend()
            if self.status != "running" or b is None:
                return
            b.stop()
            b.wait(2.0)
            self._collect()

    def estop(self) -> None:
        """Emergency stop: base stopped, arm frozen at once (any session may)."""
        self.hub.estop()

    def on_finish(self, callback: Callable[[Any, dict[str, Any]], None]) -> None:
        """Call ``callback(session, result)`` whenever a run ends."""
        self._on_finish.append(callback)

    def tick(self, wall_dt: float) -> None:
        """Take the robots' new samples; store the run once it has ended (called by the manager)."""
        with self.lock:
            if self._refresh_pending:
                self._refresh_pending = False
                self.version += 1
            if self.status == "running":
                self._collect()

    def advance_now(self, seconds: float) -> None:
        raise SessionError("the robots run in real time: POST /run, then poll GET /sessions/{id}")

    def _collect(self) -> None:
        """New samples from the backend; when its run has ended, the result."""
        b = self._backend()
        if b is None:
            if self._active:  # a service without a backend to read (nothing ran)
                self._active = False
                self.status = "stopped"
                self._touch()
            return
        done = not b.running
        chunk = b.chunk(self._taken)
        if chunk["t"].size:
            self._ingest(chunk)
            self._taken += int(chunk["t"].size)
            self.last_active = time.time()
        if done:
            self._finish(b)

    def _ingest(self, chunk: dict[str, np.ndarray]) -> None:
        nv = len(self.axes)
        t, y, r = chunk["t"], chunk["y"], chunk["r"]
        err = r - y[:, :nv]
        if self._seam is not None:  # the trapezoid across the previous chunk's last sample
            self._itae += itae_increment(np.concatenate(([self._seam[0][0]], t)), np.vstack((self._seam[1], err)))
        else:
            self._itae += itae_increment(t, err)
        self._seam = (t[-1:], err[-1:])
        running = self._itae.copy()
        for i in range(t.size):
            self._plot.append(np.concatenate(([t[i]], y[i, :nv], r[i], err[i], running)))
        if "base_linear" in self.axes:
            xy = y[-1, 2 * nv : 2 * nv + 2]
            if not self._trail or np.hypot(xy[0] - self._trail[-1][0], xy[1] - self._trail[-1][1]) > 0.01:
                self._trail.append((float(xy[0]), float(xy[1])))
        self._last = {k: v[-1] for k, v in chunk.items()}
        self._t = float(t[-1])

    def _finish(self, backend: Any) -> None:
        trace = backend.trace()
        self._trace = trace
        self._active = False
        self.status = backend.status if backend.status in ENDED else "stopped"
        fault = backend.fault
        self._t_fail = trace.t_fail
        if self.status == "faulted" and fault is not None:
            self.message = f"faulted ({fault.kind}) at t = {fault.t:.2f} s: {fault.message}; the trace so far is kept"
        elif self.status == "estopped":
            self.message = "EMERGENCY STOP: base stopped, arm frozen; reset to run again"
        else:
            self.message = f"run {self.status} on the robots at {backend.loop_stats()['rate_hz']:.1f} Hz"
        result = self._result(trace, backend)
        if self.store is not None and trace.t.size:
            try:
                result["run_id"] = self.store.add(trace, self.id, self._events)
            except StoreError as exc:
                self.message = f"{self.message}; not saved: {exc}"
        self.results.append(result)
        self._touch()
        for cb in list(self._on_finish):
            try:
                cb(self, result)
            except Exception:
                log.exception("on_finish callback failed")

    def _result(self, trace: Trace, backend: Any) -> dict[str, Any]:
        metrics = ({a: axis_metrics(trace.t, trace.position[:, i], trace.reference[:, i]) for i, a in enumerate(trace.axes)}
                   if trace.t.size >= 2 else {})
        fault = backend.fault
        return {"name": self.scenario.name, "status": self.status, "t_fail": trace.t_fail,
                "controller": self.scenario.controller.kind,
                "gains": {a: g.model_dump() for a, g in self.scenario.controller.gains.items()},
                "metrics": metrics, "run_id": None, "hardware": True, "loop": backend.loop_stats(),
                "fault": None if fault is None else {"kind": fault.kind, "message": fault.message, "t": fault.t}}

    # ----- views --------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything a view shows, as plain numbers (SI, radians), plus ``hardware``: holder, fault, loop."""
        with self.lock:
            nv = len(self.axes)
            last = self._last
            init = self.scenario.initial.positions
            if last is not None:
                y = last["y"]
                pos, vel, ref = y[:nv], y[nv : 2 * nv], last["r"]
                xy = y[2 * nv : 2 * nv + 2] if y.shape[0] > 2 * nv else np.zeros(2)
                measured, actuator, force = last["pm"], last["u"], last["tau"]
            else:
                pos = np.array([init.get(a, 0.0) for a in self.axes])
                vel, ref = np.zeros(nv), pos.copy()
                xy = np.array([self.scenario.initial.x, self.scenario.initial.y])
                measured, actuator, force = pos, np.zeros(len(ACTUATORS[self.scenario.model])), np.zeros(nv)
            b = getattr(self.service, "backend", None)
            mine = b is not None and (self._active or self.status in ENDED)
            fault = b.fault if mine else None
            hardware = {"holds": self.holds, "holder": self.service.lock.holder, "spec": getattr(self.service, "spec", None),
                        "rate_hz": self.rate_hz, "gain_units": GAIN_UNITS[family(self.scenario.controller.kind)],
                        "fault": None if fault is None else {"kind": fault.kind, "message": fault.message, "t": fault.t},
                        "loop": self._loop_stats(b) if mine else None}
            return {
                "id": self.id, "status": self.status, "t": self._t, "duration": self.scenario.timing.duration,
                "model": self.scenario.model, "axes": list(self.axes), "speed": self.speed, "lag": self.lag,
                "position": np.asarray(pos).tolist(), "velocity": np.asarray(vel).tolist(),
                "reference": np.asarray(ref).tolist(), "base_xy": np.asarray(xy).tolist(),
                "measured": np.asarray(measured).tolist(), "actuator": np.asarray(actuator).tolist(),
                "generalized_force": np.asarray(force).tolist(), "itae": self._itae.tolist(), "active_disturbances": [],
                "test": None, "controller": self.scenario.controller.kind, "version": self.version, "message": self.message,
                "trail": list(self._trail), "hardware": hardware,
            }

    def _loop_stats(self, backend: Any) -> dict[str, Any] | None:
        """The backend's loop figures, computed again only when new samples came in."""
        key = (self._taken, self.status)
        if self._stats[0] != key:
            self._stats = (key, backend.loop_stats())
        return self._stats[1]

    def plot_window(self) -> np.ndarray:
        """Rolling window (rows: t, positions, references, errors, running ITAE)."""
        with self.lock:
            if not self._plot:
                return np.zeros((0, 1 + 4 * len(self.axes)))
            return np.array(self._plot)

    def current_trace(self) -> Trace:
        """The run so far (or the last run) as a Trace."""
        with self.lock:
            b = self._backend()
            if b is not None:
                return b.trace()
            if self._trace is not None:
                return self._trace
            n, nu = len(self.axes), len(ACTUATORS[self.scenario.model])
            ny = 2 * n + (2 if "base_linear" in self.axes else 0)
            empty = {"t": np.zeros(0), "y": np.zeros((0, ny)), "r": np.zeros((0, n)), "rd": np.zeros((0, n)),
                     "pm": np.zeros((0, n)), "tau": np.zeros((0, n)), "u": np.zeros((0, nu))}
            return trace_from_samples(self.scenario, empty, self.status, None, 0.0)

    # ----- leaving the robots ------------------------------------------------------------------------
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
                hw._collect()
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
