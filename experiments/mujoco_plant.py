"""Run a :class:`~sim.scenario.Scenario` with MuJoCo as the plant (the exported MJCF).

The second engine for the cross-check: MuJoCo integrates the MJCF of
:func:`robot.description.build_mjcf` with its own RK4 at the scenario's
control period; torques (open-loop, or from a controller callback) and
disturbance pulses are held over each period, as in mmlab's discrete mode.
The result is an mmlab :class:`~sim.trace.Trace`, so the validation checks
read both engines' runs the same way. Needs the optional ``mujoco`` package.

State mapping (MJCF qpos ``[base_x, base_y, base_yaw, waist, shoulder,
elbow]``, the base part only with a base): heading ``phi = base_yaw``, speed
along the heading ``v = x_d cos(phi) + y_d sin(phi)``; the run loop is
:class:`experiments.engine_plant.EnginePlant`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from experiments.engine_plant import Controller, EnginePlant, initial_planar_pose
from robot.description import build_mjcf
from robot.params import RobotParams, load_params
from sim.build import body_com, model_and_tree
from sim.scenario import DisturbanceSpec, Scenario
from sim.trace import Trace


def import_mujoco() -> Any:
    """The ``mujoco`` module; ImportError naming the extra when it is missing."""
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError("the MuJoCo cross-check needs the 'mujoco' package: pip install 'mmlab[mujoco]'") from exc
    return mujoco


class MujocoPlant(EnginePlant):
    """One MJCF model and its data, read and written in mmlab's axis layout."""

    def __init__(self, scenario: Scenario, params: RobotParams | None = None) -> None:
        mujoco = import_mujoco()
        self.mj = mujoco
        self.scenario = scenario
        self.params = params or load_params(scenario.params)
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
            qpos[:3], qvel[:3] = initial_planar_pose(init)
        if self.has_arm:
            for i, axis in enumerate(("waist", "shoulder", "elbow")):
                qpos[self._arm.start + i] = init.positions.get(axis, 0.0)
                qvel[self._arm.start + i] = init.velocities.get(axis, 0.0)
        self.mj.mj_forward(self.model, self.data)

    def heading(self) -> float:
        return float(self.data.qpos[2]) if self.has_base else 0.0

    def xy(self) -> np.ndarray:
        return self.data.qpos[:2].copy()

    def arm_positions(self) -> np.ndarray:
        return self.data.qpos[self._arm].copy()

    def velocities(self) -> np.ndarray:
        qv = self.data.qvel
        if not self.has_base:
            return qv[:3].copy()
        phi = self.heading()
        base = [qv[0] * np.cos(phi) + qv[1] * np.sin(phi), qv[2]]
        return np.concatenate((base, qv[3:6])) if self.has_arm else np.array(base)

    def side_speed(self) -> float:
        phi = self.heading()
        return float(-self.data.qvel[0] * np.sin(phi) + self.data.qvel[1] * np.cos(phi))

    def _apply_disturbances(self, active: list[DisturbanceSpec]) -> None:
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

    def hold(self, u: np.ndarray, active: list[DisturbanceSpec]) -> None:
        self.data.ctrl[:] = u
        self._apply_disturbances(active)

    def advance(self, t_next: float) -> None:
        self.mj.mj_step(self.model, self.data)


def run_in_mujoco(scenario: Scenario, controller: Controller | None = None) -> Trace:
    """Run ``scenario`` in MuJoCo from the exported MJCF (interop rod radius) and return the Trace."""
    return MujocoPlant(scenario).run(controller)
