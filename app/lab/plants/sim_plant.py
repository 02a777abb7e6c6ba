"""The simulator as a session's plant: :class:`sim.simulation.Simulation` stepped at the session's pace."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.lab.protocol import SIMULATOR, Chunk
from robot.model.axes import AXES
from sim.scenario import ControllerSpec, DisturbanceSpec, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import Simulation, trace_from_samples
from sim.trace import Trace

PLOT_RATE_HZ = 50.0
PLOT_WINDOW_S = 10.0
MAX_BACKLOG_S = 1.0
"""Simulated seconds a session held back by its CPU share may fall behind and still catch up; beyond, it
just runs slower than real time."""


class SimPlant:
    """The simulator: every change allowed (policy :data:`~app.lab.protocol.SIMULATOR`); runs at
    ``speed`` simulated seconds per wall second, paused and resumed at will."""

    policy = SIMULATOR
    actions_block = False
    """Its actions never wait on I/O (all in memory, well under a millisecond): the API may run them
    on its event loop."""
    ended = ("finished", "diverged")
    plot_rows = int(PLOT_WINDOW_S * PLOT_RATE_HZ)

    def __init__(self) -> None:
        self.sim: Simulation | None = None
        self._due = 0.0
        self._behind = 0.0
        """Simulated s given up beyond ``MAX_BACKLOG_S`` (counted in ``lag``)."""
        self.throttled = False
        """Whether the last advance was held to the session's CPU share."""
        self.lag = 0.0

    @property
    def t(self) -> float:
        """Run time of the simulator, s."""
        return float(self.sim.t)

    @property
    def t_fail(self) -> float | None:
        return self.sim.t_fail

    @property
    def disturbances(self) -> list[DisturbanceSpec]:
        return self.sim.disturbances

    @property
    def due(self) -> float:
        """Simulated seconds due and not yet stepped (s)."""
        return self._due

    def prepare(self, scenario: Scenario, test_name: str | None, running: bool) -> Scenario:
        return scenario

    def reset(self, scenario: Scenario, status: str) -> tuple[str, str | None]:
        """A new simulation of ``scenario`` at its initial state; its first sample is the next :meth:`advance`."""
        self.sim = Simulation(scenario)
        self._due = 0.0
        self._behind = 0.0
        self.throttled = False
        self.lag = 0.0
        return "ready", None

    def first(self) -> Chunk:
        return self.sim.advance(0)

    def start(self, scenario: Scenario) -> str | None:
        return None

    def halt(self) -> bool:
        """Pause: the run continues on the next :meth:`start`."""
        return False

    def advance(self, wall_dt: float, speed: float, scenario: Scenario,
                max_steps: int | None = None) -> tuple[Chunk | None, str | None]:
        """Step by ``wall_dt * speed`` simulated seconds (whole control periods, the rest carried over),
        at most ``max_steps`` periods (the session's CPU share): what is left stays due, up to
        ``MAX_BACKLOG_S``; ``lag`` counts all of it (wall s behind real time). Returns (the new samples,
        ``diverged`` / ``finished`` when the run ended)."""
        sim = self.sim
        dt = sim.dt
        self._due += wall_dt * speed
        remaining = scenario.timing.n_steps - sim.step_index
        n = min(int(self._due / dt + 1e-9), remaining)
        self.throttled = max_steps is not None and n > max_steps
        if self.throttled:
            n = max_steps
        chunk = None
        if n > 0:
            self._due -= n * dt
            chunk = sim.advance(n)
        if self._due > MAX_BACKLOG_S:  # beyond catching up: the session runs slower than real time
            self._behind += self._due - MAX_BACKLOG_S
            self._due = MAX_BACKLOG_S
        self.lag = (max(0.0, self._due - dt) + self._behind) / max(speed, 1e-9)
        if sim.status != "running":
            return chunk, "diverged"
        if sim.step_index >= scenario.timing.n_steps:
            return chunk, "finished"
        return chunk, None

    def controller_for(self, scenario: Scenario, kind: str) -> tuple[ControllerSpec, str]:
        return ControllerSpec.model_validate({**scenario.controller.model_dump(), "kind": kind}), ""

    def set_controller(self, spec: ControllerSpec) -> None:
        self.sim.set_controller(spec)

    def set_gains(self, axis: str, kp: float, kd: float) -> None:
        self.sim.set_gains(axis, kp, kd)

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        self.sim.set_reference(axis, spec)

    def set_sensor(self, spec: SensorSpec) -> None:
        self.sim.set_sensor(spec)

    def set_disturbances(self, disturbances: list[DisturbanceSpec]) -> None:
        self.sim.set_disturbances(disturbances)

    @property
    def params(self) -> Any:
        return self.sim.params

    def finish(self, scenario: Scenario, samples: Chunk, status: str) -> Trace:
        return trace_from_samples(scenario, samples, status, self.sim.t_fail, 0.0)

    def end_message(self, status: str) -> str:
        t_fail = self.sim.t_fail
        if self.sim.failure is not None and "control law" in self.sim.failure:
            return f"run stopped: {self.sim.failure}"
        return f"run {status}" + (f" at t = {t_fail:.3f} s" if t_fail is not None else "")

    def result_extra(self) -> dict[str, Any]:
        return {}

    def snapshot_extra(self, status: str, scenario: Scenario) -> dict[str, Any]:
        return {}

    def current_trace(self, scenario: Scenario, samples: Chunk, status: str) -> Trace:
        return trace_from_samples(scenario, samples, status, self.sim.t_fail, 0.0)

    def stability(self, scenario: Scenario, status: str) -> dict[str, Any]:
        """Will the discrete loop hold the current gains? :func:`sim.stability.discrete_loop_stability`
        linearised at the current configuration; not applicable to continuous control or no controller."""
        from sim.stability import discrete_loop_stability

        kind = scenario.controller.kind
        timing = scenario.timing
        out: dict[str, Any] = {"controller": kind, "control": timing.control, "rate_hz": timing.rate_hz,
                               "applicable": False, "stable": None, "spectral_radius": None}
        if kind == "none":
            return {**out, "message": "no feedback controller: nothing to check"}
        if timing.control == "continuous":
            return {**out, "message": "continuous control: the controller runs inside the integrator, no discrete-loop limit"}
        axes = AXES[scenario.model]
        nv = len(axes)
        y = self.sim.y.copy()
        q0 = np.concatenate((y[2 * nv : 2 * nv + 2], y[1:nv])) if "base_linear" in axes else y[:nv]
        if not np.all(np.isfinite(q0)):
            return {**out, "message": f"the run has {status} (the state is not finite): reset the session first"}
        kp, kd = self.sim.ctrl.kp.copy(), self.sim.ctrl.kd.copy()
        model, dt, encoder = self.sim.model, self.sim.dt, scenario.sensor.kind == "encoder"
        report = discrete_loop_stability(model, q0, kp, kd, dt, "pd" if kind == "pd" else "ctp", encoder)
        return {**out, "applicable": True, "stable": report.stable, "spectral_radius": report.spectral_radius,
                "message": report.message()}
