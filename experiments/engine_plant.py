"""The run loop shared by the other engines' plants (MuJoCo, Drake): a Scenario in, an mmlab Trace out.

An engine's plant (:class:`EnginePlant`) reads its state in mmlab's axis layout and holds torques and
disturbance pulses over one control period; :meth:`EnginePlant.run` samples it, calls the controller and
records the Trace, as mmlab's discrete mode does (zero-order hold at the scenario's rate).

The base's path length ``s`` is the sum of each period's displacement along its mean heading (exact for
straight motion; a chord instead of an arc when turning, relative error (omega dt)^2/24).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from robot.model.axes import ACTUATORS, AXES
from sim.scenario import DisturbanceSpec, InitialState, Scenario
from sim.trace import Trace

Controller = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""``u = controller(t, positions, velocities)`` on mmlab's axes (actuator torques, N*m)."""


def on_period(spec: DisturbanceSpec, t: float, dt: float) -> bool:
    """Pulse active over the period starting at ``t`` (times on the sample grid, as mmlab snaps them)."""
    k = round(t / dt)
    return round(spec.t0 / dt) <= k < round(spec.t1 / dt)


def initial_planar_pose(init: InitialState) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The base's world pose (x, y, yaw) and its velocity (x_d, y_d, yaw_d) from a scenario's initial block."""
    phi = init.positions.get("base_angular", 0.0)
    s0 = init.positions.get("base_linear", 0.0)
    v0 = init.velocities.get("base_linear", 0.0)
    pose = (init.x + s0 * np.cos(phi), init.y + s0 * np.sin(phi), phi)
    return pose, (v0 * np.cos(phi), v0 * np.sin(phi), init.velocities.get("base_angular", 0.0))


class EnginePlant(ABC):
    """An engine's model of a scenario's robot; subclasses read the state and hold the inputs."""

    scenario: Scenario

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.scenario.model]

    @property
    def has_base(self) -> bool:
        return self.scenario.model != "arm"

    @property
    def has_arm(self) -> bool:
        return self.scenario.model != "base"

    @abstractmethod
    def heading(self) -> float:
        """Base heading phi (rad); 0 without a base."""

    @abstractmethod
    def xy(self) -> np.ndarray:
        """The base origin's world position (m)."""

    @abstractmethod
    def arm_positions(self) -> np.ndarray:
        """Waist, shoulder, elbow angles (rad)."""

    @abstractmethod
    def velocities(self) -> np.ndarray:
        """Quasi-velocities in mmlab's order: [v, omega, th_d...] (base speed along the heading)."""

    @abstractmethod
    def side_speed(self) -> float:
        """Speed across the heading (m/s): what the thesis's no-side-slip constraint keeps at zero."""

    @abstractmethod
    def hold(self, u: np.ndarray, active: list[DisturbanceSpec]) -> None:
        """Hold actuator torques ``u`` (mmlab's order) and the active pulses over the next period."""

    @abstractmethod
    def advance(self, t_next: float) -> None:
        """Integrate to ``t_next`` (s), one control period on."""

    def run(self, controller: Controller | None = None) -> Trace:
        """Run to the scenario's end; torques from ``controller`` plus the open-loop ones, held per period."""
        sc = self.scenario
        dt, n = sc.timing.dt, sc.timing.n_steps
        actuators = ACTUATORS[sc.model]
        u_open = np.array([sc.controller.open_loop_torques.get(a, 0.0) for a in actuators])
        nv = len(self.axes)
        t_all = np.arange(n + 1) * dt
        pos, vel, xy = np.zeros((n + 1, nv)), np.zeros((n + 1, nv)), np.zeros((n + 1, 2))
        act = np.zeros((n + 1, len(actuators)))
        side = 0.0
        start = time.perf_counter()
        if self.has_base:
            pos[0, 0] = sc.initial.positions.get("base_linear", 0.0)
        for k in range(n + 1):
            t = k * dt
            vel[k] = self.velocities()
            if self.has_base:
                pos[k, 1], xy[k] = self.heading(), self.xy()
                side = max(side, abs(self.side_speed()))
            if self.has_arm:
                pos[k, -3:] = self.arm_positions()
            u = u_open + (controller(t, pos[k], vel[k]) if controller is not None else 0.0)
            act[k] = u
            if k == n:
                break
            self.hold(u, [d for d in sc.disturbances if on_period(d, t, dt)])
            self.advance((k + 1) * dt)
            if self.has_base:  # path length: the step's displacement along its mean heading
                phi = 0.5 * (pos[k, 1] + self.heading())
                step = self.xy() - xy[k]
                pos[k + 1, 0] = pos[k, 0] + step[0] * np.cos(phi) + step[1] * np.sin(phi)
        zeros = np.zeros_like(pos)
        return Trace(scenario=sc, axes=self.axes, actuators=actuators, t=t_all, position=pos, velocity=vel, base_xy=xy,
                     reference=zeros, reference_velocity=zeros, measured=pos, generalized_force=zeros, actuator=act,
                     status="finished", wall_time=time.perf_counter() - start, info={"max_side_speed_mps": side})
