"""Run a :class:`~sim.scenario.Scenario` with MuJoCo as the plant (the exported MJCF).

The second engine for the cross-check: MuJoCo integrates the MJCF of
:func:`robot.description.build_mjcf` with its own RK4 at the scenario's
control period; torques (open-loop, or from a controller callback) and
disturbance pulses are held over each period, as in mmlab's discrete mode.
The result is an mmlab :class:`~sim.trace.Trace`, so the validation checks
read both engines' runs the same way. Needs the optional ``mujoco`` package.

State mapping (MJCF qpos ``[base_x, base_y, base_yaw, waist, shoulder,
elbow]``, the base part only with a base): heading ``phi = base_yaw``, speed
along the heading ``v = x_d cos(phi) + y_d sin(phi)``, path length ``s`` the
sum of each period's displacement along its mean heading (exact for straight
motion; a chord instead of an arc when turning, relative error (omega dt)^2/24).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robot.description import build_mjcf
from robot.model.axes import ACTUATORS, AXES
from robot.params import RobotParams, load_params
from sim.build import body_com, model_and_tree
from sim.scenario import DisturbanceSpec, Scenario
from sim.trace import Trace

Controller = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""``u = controller(t, positions, velocities)`` on mmlab's axes (actuator torques, N*m)."""


def import_mujoco() -> Any:
    """The ``mujoco`` module; ImportError naming the extra when it is missing."""
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError("the MuJoCo cross-check needs the 'mujoco' package: pip install 'mmlab[mujoco]'") from exc
    return mujoco


class MujocoPlant:
    """One MJCF model and its data, read and written in mmlab's axis layout."""

    def __init__(self, scenario: Scenario, params: RobotParams | None = None) -> None:
        mujoco = import_mujoco()
        self.mj = mujoco
        self.scenario = scenario
        self.params = params or load_params(scenario.params)
        self.axes = AXES[scenario.model]
        self.has_base = "base_linear" in self.axes
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(self.params, scenario.model, timestep=scenario.timing.dt, limits=False))
        self.data = mujoco.MjData(self.model)
        self._arm = slice(3, 6) if self.has_base else slice(0, 3)
        self._dist_model = model_and_tree(scenario.model, scenario.params)[0]
        self.set_initial()

    def set_initial(self) -> None:
        """qpos/qvel from the scenario's initial block."""
        init = self.scenario.initial
        qpos, qvel = self.data.qpos, self.data.qvel
        if self.has_base:
            phi = init.positions.get("base_angular", 0.0)
            s0 = init.positions.get("base_linear", 0.0)
            v0 = init.velocities.get("base_linear", 0.0)
            qpos[:3] = (init.x + s0 * np.cos(phi), init.y + s0 * np.sin(phi), phi)
            qvel[:3] = (v0 * np.cos(phi), v0 * np.sin(phi), init.velocities.get("base_angular", 0.0))
        if self.scenario.model != "base":
            for i, axis in enumerate(("waist", "shoulder", "elbow")):
                qpos[self._arm.start + i] = init.positions.get(axis, 0.0)
                qvel[self._arm.start + i] = init.velocities.get(axis, 0.0)
        self.mj.mj_forward(self.model, self.data)

    def heading(self) -> float:
        """Base heading phi (rad); 0 without a base."""
        return float(self.data.qpos[2]) if self.has_base else 0.0

    def velocities(self) -> np.ndarray:
        """Quasi-velocities in mmlab's order: [v, omega, th_d...] (base speed along the heading)."""
        qv = self.data.qvel
        if not self.has_base:
            return qv[:3].copy()
        phi = self.heading()
        base = [qv[0] * np.cos(phi) + qv[1] * np.sin(phi), qv[2]]
        return np.concatenate((base, qv[3:6])) if self.scenario.model != "base" else np.array(base)

    def side_speed(self) -> float:
        """Speed across the heading (m/s): what the thesis's no-side-slip constraint keeps at zero."""
        phi = self.heading()
        return float(-self.data.qvel[0] * np.sin(phi) + self.data.qvel[1] * np.cos(phi))

    def _apply_disturbances(self, t: float, active: list[DisturbanceSpec]) -> None:
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.xfrc_applied[:] = 0.0
        for spec in active:
            if spec.kind == "axis":
                self._axis_force(str(spec.axis), spec.magnitude)
                continue
            body = self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_BODY, str(spec.body))
            force = np.asarray(spec.force, dtype=float)
            point = body_com(self._dist_model, str(spec.body)) if spec.point == "com" else spec.point
            at = d.xpos[body] + d.xmat[body].reshape(3, 3) @ np.asarray(point, dtype=float)
            d.xfrc_applied[body, :3] += force
            d.xfrc_applied[body, 3:] += np.asarray(spec.torque, dtype=float) + np.cross(at - d.xipos[body], force)

    def _axis_force(self, axis: str, magnitude: float) -> None:
        q = self.data.qfrc_applied
        if axis == "base_linear":  # a force along the heading through the base origin
            phi = self.heading()
            q[0] += magnitude * np.cos(phi)
            q[1] += magnitude * np.sin(phi)
        elif axis == "base_angular":
            q[2] += magnitude
        else:
            q[self._arm.start + ("waist", "shoulder", "elbow").index(axis)] += magnitude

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
        for k in range(n + 1):
            t = k * dt
            self._record(k, pos, vel, xy)
            side = max(side, abs(self.side_speed())) if self.has_base else 0.0
            u = u_open + (controller(t, pos[k], vel[k]) if controller is not None else 0.0)
            act[k] = u
            if k == n:
                break
            self.data.ctrl[:] = u
            self._apply_disturbances(t, [d for d in sc.disturbances if _on(d, t, dt)])
            self.mj.mj_step(self.model, self.data)
            if self.has_base:  # path length: the step's displacement along its mean heading
                phi = 0.5 * (pos[k, 1] + self.heading())
                step = self.data.qpos[:2] - xy[k]
                pos[k + 1, 0] = pos[k, 0] + step[0] * np.cos(phi) + step[1] * np.sin(phi)
        zeros = np.zeros_like(pos)
        return Trace(scenario=sc, axes=self.axes, actuators=actuators, t=t_all, position=pos, velocity=vel, base_xy=xy,
                     reference=zeros, reference_velocity=zeros, measured=pos, generalized_force=zeros, actuator=act,
                     status="finished", wall_time=time.perf_counter() - start, info={"max_side_speed_mps": side})

    def _record(self, k: int, pos: np.ndarray, vel: np.ndarray, xy: np.ndarray) -> None:
        qpos = self.data.qpos
        vel[k] = self.velocities()
        if self.has_base:
            if k == 0:
                pos[0, 0] = self.scenario.initial.positions.get("base_linear", 0.0)
            pos[k, 1] = qpos[2]
            xy[k] = qpos[:2]
            if self.scenario.model != "base":
                pos[k, 2:] = qpos[3:6]
        else:
            pos[k] = qpos[:3]


def _on(spec: DisturbanceSpec, t: float, dt: float) -> bool:
    """Pulse active over the period starting at ``t`` (times on the sample grid, as mmlab snaps them)."""
    k = round(t / dt)
    return round(spec.t0 / dt) <= k < round(spec.t1 / dt)


def run_in_mujoco(scenario: Scenario, controller: Controller | None = None) -> Trace:
    """Run ``scenario`` in MuJoCo from the exported MJCF (interop rod radius) and return the Trace."""
    return MujocoPlant(scenario).run(controller)
