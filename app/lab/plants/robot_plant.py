"""The robots as a session's plant: :class:`~sim.plants.robot_loop.RobotLoop` through
:class:`~sim.plants.lab_robots.LabRobots`, in real time.

Differences from the simulator, all refused with a message rather than ignored (:func:`robots_policy`):
the robots run in real time (speed 1x, no ``advance``), take no simulated disturbances or sensor
noise, and do not run the model checks. Gains are in hardware units
(:data:`~sim.plants.robot_gains.HARDWARE_GAINS`: PD, a velocity setpoint per axis, Kp in 1/s and Kd
dimensionless; CTP, ``e'' + Kd e' + Kp e = 0``, Kp in 1/s² and Kd in 1/s) and are checked against
the 25 Hz loop (:func:`~sim.plants.robot_gains.hardware_loop_radius`). A run that ends (finished,
stopped by pause, faulted, e-stopped) is the loop's Trace, kept up to the fault.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.lab.protocol import MAX_RUN_S, Chunk, PlantPolicy, SessionError
from robot.hardware.errors import HardwareError
from robot.hardware.safety import HardwareBusyError
from robot.model.axes import ACTUATORS, AXES
from sim.plants.lab_robots import LabRobots
from sim.plants.robot_gains import HARDWARE_GAINS, hardware_loop_radius
from sim.scenario import ControllerSpec, DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import trace_from_samples
from sim.trace import Trace

PLOT_WINDOW_S = 10.0
"""Length of the live plots' window, s (every loop sample is kept: 25 Hz is below the plots' rate)."""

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
    """Why the robots' loop cannot hold these gains (empty: it can), one line per axis. A custom law's
    gains mean what its text makes of them, so no loop model applies: not checked (the safety limits
    of :class:`~robot.hardware.safety.SafetyLimits` still clip every command)."""
    out: list[str] = []
    if kind == "custom":
        return out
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
        base_models=False,
        gain_units=lambda kind: GAIN_UNITS[family(kind)],
        gain_problems=lambda kind, gains: gain_problems(kind, gains, rate_hz),
        refusals={"speed": "speed: the robots run in real time (1x)",
                  "advance": "the robots run in real time: POST /run, then poll GET /sessions/{id}",
                  "sensor": "sensor: the robots measure with their own encoders (no simulated noise)",
                  "disturbances": "disturbances cannot be applied to the real robots",
                  "model_checks": "the model checks run on the simulator: release the robots first",
                  "base_model": "base_model: the robots are the real base; choose a base model on the simulator"})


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


class RobotPlant:
    """The robots, driven for the session holding them (``holder``, ``session:<id>``).

    Args:
        service: the robots.
        rate_hz: their loop's rate, Hz.
        holder: the lock holder name of the session.
    """

    actions_block = True
    """Its actions may wait on the robots (pause waits for the loop to stop, reset may reconnect):
    the API runs them in worker threads, never on its event loop."""
    ended = ENDED
    lag = 0.0

    def __init__(self, service: LabRobots, rate_hz: float, holder: str) -> None:
        self.service = service
        self.rate_hz = rate_hz
        self.holder = holder
        self.policy = robots_policy(rate_hz)
        self.plot_rows = int(PLOT_WINDOW_S * rate_hz) + 1
        self.disturbances: list[DisturbanceSpec] = []
        """None: the robots take no simulated pulses."""
        self.reset_run()

    def reset_run(self) -> None:
        """Forget the current run (nothing is stopped)."""
        self._active = False
        self._taken = 0
        self._trace: Trace | None = None
        self.t = 0.0
        self.t_fail: float | None = None
        self._seam: Chunk | None = None
        self._stats: tuple[tuple[int, str], dict[str, Any] | None] = ((-1, ""), None)

    @property
    def holds(self) -> bool:
        """Whether the session still holds the robots."""
        return self.service.lock.holder == self.holder

    def backend(self) -> Any:
        b = getattr(self.service, "backend", None)
        return b if self._active and b is not None else None

    def require_holder(self) -> None:
        if not self.holds:
            sid = self.holder.removeprefix("session:")
            raise SessionError(f"session {sid} does not hold the robots any more (holder: {self.service.lock.holder})")

    # ----- configuration ------------------------------------------------------------------
    def prepare(self, scenario: Scenario, test_name: str | None, running: bool) -> Scenario:
        """``scenario`` as a run on the robots (gains in hardware units, the loop's rate); refused with
        what the robots cannot do."""
        if test_name is not None:
            self.policy.refuse("model_checks")
        if scenario.disturbances:
            raise SessionError("disturbances: the real robots take no simulated disturbances")
        if scenario.controller.kind == "none":
            raise SessionError(OPEN_LOOP_REFUSED)
        self.policy.check_gains(scenario.controller.kind, dict(scenario.controller.gains))
        if running:
            raise SessionError("a run is in progress on the robots: pause (stop) it first")
        timing = {**scenario.timing.model_dump(), "control": "discrete", "rate_hz": self.rate_hz}
        return Scenario.model_validate({**scenario.model_dump(), "timing": timing})

    def reset(self, scenario: Scenario, status: str) -> tuple[str, str | None]:
        """Forget the run; after a fault or an e-stop reconnect the robots. (status, message)."""
        needs_recovery = status in ("faulted", "estopped")
        self.reset_run()
        if needs_recovery and self.holds:
            try:
                again = self.service.recover()
            except (HardwareError, OSError, RuntimeError, TimeoutError) as exc:
                return "faulted", f"the robots could not be reconnected: {exc}"
            return "ready", "ready; reconnected " + ", ".join(again) if again else "ready; motors on again"
        return "ready", "ready"

    def first(self) -> Chunk | None:
        return None

    def controller_for(self, scenario: Scenario, kind: str) -> tuple[ControllerSpec, str]:
        """The controller ``kind``; a change of family (PD <-> CTP) loads that family's hardware gains
        (then the note says so)."""
        if kind == "none":
            raise SessionError(OPEN_LOOP_REFUSED)
        old = scenario.controller
        gains = {a: g.model_dump() for a, g in old.gains.items()}
        if family(kind) != family(old.kind):
            gains = hardware_gains(kind, scenario.model)
        spec = ControllerSpec.model_validate({**old.model_dump(), "kind": kind, "gains": gains})
        if family(kind) == family(old.kind):
            return spec, ""
        kp_unit, kd_unit = GAIN_UNITS[family(kind)]
        return spec, f"{kind}: hardware gains loaded (Kp in {kp_unit}, Kd in {kd_unit})"

    def _running_backend(self) -> Any:
        b = self.backend()
        return b if b is not None and b.running else None

    def set_controller(self, spec: ControllerSpec) -> None:
        b = self._running_backend()
        if b is not None:
            b.set_controller(spec)

    def set_gains(self, axis: str, kp: float, kd: float) -> None:
        b = self._running_backend()
        if b is not None:
            b.set_gains(axis, kp, kd)

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        b = self._running_backend()
        if b is not None:
            b.set_reference(axis, spec)

    def set_sensor(self, spec: SensorSpec) -> None:
        self.policy.refuse("sensor")

    def set_disturbances(self, disturbances: list[DisturbanceSpec]) -> None:
        self.policy.refuse("disturbances")

    def stability(self, scenario: Scenario, status: str) -> dict[str, Any]:
        """Whether the robots' loop holds the current gains (:func:`~sim.plants.robot_gains.hardware_loop_radius`)."""
        spec = scenario.controller
        rate = self.rate_hz
        out: dict[str, Any] = {"controller": spec.kind, "control": "discrete", "rate_hz": rate}
        if spec.kind == "none":
            return {**out, "applicable": False, "stable": None, "spectral_radius": None,
                    "message": "no feedback controller: nothing to check"}
        radius = max((hardware_loop_radius(family(spec.kind), g.kp, g.kd, rate) for g in spec.gains.values()), default=0.0)
        problems = gain_problems(spec.kind, dict(spec.gains), rate)
        message = "; ".join(problems) if problems else f"the {rate:g} Hz loop on the robots holds these gains"
        return {**out, "applicable": True, "stable": not problems, "spectral_radius": radius, "message": message}

    # ----- running --------------------------------------------------------------------------
    def start(self, scenario: Scenario) -> str | None:
        """Start a run on the robots from where they stand."""
        self.require_holder()
        try:
            self.service.run(self.holder, scenario)
        except HardwareBusyError as exc:
            raise SessionError(str(exc)) from None
        except (HardwareError, RuntimeError, ValueError, TimeoutError, OSError) as exc:
            raise SessionError(f"the robots could not start: {exc}") from None
        self._active = True
        self._taken = 0
        return "running on the robots"

    def halt(self) -> bool:
        """Stop the run: base stopped, arm frozen (the run ends; the next :meth:`advance` collects it)."""
        b = self.backend()
        if b is not None:
            b.stop()
            b.wait(2.0)
        return True

    def advance(self, wall_dt: float, speed: float, scenario: Scenario,
                max_steps: int | None = None) -> tuple[Chunk | None, str | None]:
        """The loop's new samples (the previous chunk's last row first); its end status once its run ended.
        The robots run in real time: ``max_steps`` does not apply."""
        b = self.backend()
        if b is None:
            if self._active:  # a service without a backend to read (nothing ran)
                self._active = False
                return None, "stopped"
            return None, None
        done = not b.running
        chunk = b.chunk(self._taken)
        out = None
        if chunk["t"].size:
            self._taken += int(chunk["t"].size)
            out = chunk if self._seam is None else {k: np.concatenate((self._seam[k], v)) for k, v in chunk.items()}
            self._seam = {k: v[-1:] for k, v in chunk.items()}
            self.t = float(chunk["t"][-1])
        if done:
            return out, b.status if b.status in ENDED else "stopped"
        return out, None

    def finish(self, scenario: Scenario, samples: Chunk, status: str) -> Trace:
        """The loop's trace of the run that ended (up to a fault)."""
        b = getattr(self.service, "backend", None)
        trace = b.trace() if b is not None else self.current_trace(scenario, samples, status)
        self._trace = trace
        self._active = False
        self.t_fail = trace.t_fail
        return trace

    def end_message(self, status: str) -> str:
        b = getattr(self.service, "backend", None)
        fault = None if b is None else b.fault
        if status == "faulted" and fault is not None:
            return f"faulted ({fault.kind}) at t = {fault.t:.2f} s: {fault.message}; the trace so far is kept"
        if status == "estopped":
            return "EMERGENCY STOP: base stopped, arm frozen; reset to run again"
        rate = b.loop_stats()["rate_hz"] if b is not None else self.rate_hz
        return f"run {status} on the robots at {rate:.1f} Hz"

    def result_extra(self) -> dict[str, Any]:
        b = getattr(self.service, "backend", None)
        fault = None if b is None else b.fault
        return {"hardware": True, "loop": None if b is None else b.loop_stats(),
                "fault": None if fault is None else {"kind": fault.kind, "message": fault.message, "t": fault.t}}

    # ----- views --------------------------------------------------------------------------------
    def snapshot_extra(self, status: str, scenario: Scenario) -> dict[str, Any]:
        """``hardware``: holder, fault, loop."""
        b = getattr(self.service, "backend", None)
        mine = b is not None and (self._active or status in ENDED)
        fault = b.fault if mine else None
        return {"hardware": {
            "holds": self.holds, "holder": self.service.lock.holder, "spec": getattr(self.service, "spec", None),
            "rate_hz": self.rate_hz, "gain_units": GAIN_UNITS[family(scenario.controller.kind)],
            "fault": None if fault is None else {"kind": fault.kind, "message": fault.message, "t": fault.t},
            "loop": self._loop_stats(b, status) if mine else None}}

    def _loop_stats(self, backend: Any, status: str) -> dict[str, Any] | None:
        """The backend's loop figures, computed again only when new samples came in."""
        key = (self._taken, status)
        if self._stats[0] != key:
            self._stats = (key, backend.loop_stats())
        return self._stats[1]

    def current_trace(self, scenario: Scenario, samples: Chunk, status: str) -> Trace:
        """The run so far (or the last run) as a Trace."""
        b = self.backend()
        if b is not None:
            return b.trace()
        if self._trace is not None:
            return self._trace
        axes = AXES[scenario.model]
        n, nu = len(axes), len(ACTUATORS[scenario.model])
        ny = 2 * n + (2 if "base_linear" in axes else 0)
        empty = {"t": np.zeros(0), "y": np.zeros((0, ny)), "r": np.zeros((0, n)), "rd": np.zeros((0, n)),
                 "pm": np.zeros((0, n)), "tau": np.zeros((0, n)), "u": np.zeros((0, nu))}
        return trace_from_samples(scenario, empty, status, None, 0.0)
