"""Run a :class:`~sim.scenario.Scenario` with Drake as the plant: a MultibodyPlant parsed from the exported URDF.

The third engine for the cross-check. The plant is
:func:`robot.description.export_urdf` as Drake's parser reads it: masses,
inertias, joint damping (``<dynamics damping>``) and the rotor inertia
reflected through each ``<transmission>`` (``drake:rotor_inertia`` x
``drake:gear_ratio``^2, the params file's armature) all come from the file.
Drake's own continuous-time dynamics are integrated by its ``Simulator``
with its fifth-order Runge-Kutta (``RungeKutta5Integrator``) in fixed steps
of the scenario's control period (mmlab's RK4 and MuJoCo's at the same step;
Drake has no classic RK4, and its third-order one leaves test 7's zero
displacement at 4e-9 m, beyond the 1e-9 m the check allows); torques and
disturbance pulses are held over each period, as in mmlab's discrete mode.
Needs the optional ``drake`` package.

Drake's parser warns that it does not model a ``<mechanicalReduction>``
other than 1 (it reads the reduction from ``drake:gear_ratio``, for the
reflected inertia only; the actuator's input is the joint torque, as the
export's effort limits are). That warning is expected and silenced here.

What the URDF does not carry (a robot file describes the robot, not where it
stands), added here from the params file as a user of the export would:

* The arm variant's root ``arm_mount`` is welded to the world.
* The base (variants ``base`` and ``mobile_manipulator``) rolls on the floor:
  a planar joint world -> ``base_link`` (x, y, yaw) with damping
  ``[Cv, Cv, Cw]``, and the wheel torques act as the thesis's input matrix
  B (eq. 2.15): a force ``tau_r/(2 Rr) + tau_l/(2 Rl)`` along the heading and
  a yaw torque ``L/(2 Rr) tau_r - L/(2 Rl) tau_l``. As in MuJoCo, the
  no-side-slip constraint (non-holonomic) is not in the plant; the largest
  side speed is reported. The wheel joints of the export spin freely
  (nothing drives them and, axially symmetric, they do not couple to the
  base's planar motion).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from experiments.engine_plant import EnginePlant, initial_planar_pose
from robot.description import ARM_JOINTS, export_urdf
from robot.params import RobotParams, load_params
from sim.build import body_com, model_and_tree
from sim.scenario import DisturbanceSpec, Scenario

PLANAR_JOINT = "base_planar"


def import_drake() -> Any:
    """The ``pydrake`` package; ImportError naming the extra when it is missing."""
    try:
        import pydrake.all
    except ImportError as exc:
        raise ImportError("the Drake cross-check needs the 'drake' package: pip install 'mmlab[drake]'") from exc
    return pydrake.all


class DrakePlant(EnginePlant):
    """A Drake MultibodyPlant of the exported URDF, read and written in mmlab's axis layout."""

    def __init__(self, scenario: Scenario, params: RobotParams | None = None) -> None:
        dk = import_drake()
        self.dk = dk
        self.scenario = scenario
        self.params = p = params or load_params(scenario.params)
        self.plant = plant = multibody_plant(scenario.model, p)
        self.simulator = dk.Simulator(plant)
        self.context = self.simulator.get_mutable_context()
        integrator = dk.ResetIntegratorFromFlags(self.simulator, "runge_kutta5", scenario.timing.dt)
        integrator.set_fixed_step_mode(True)
        self._arm_q = [plant.GetJointByName(j).position_start() for j in ARM_JOINTS] if self.has_arm else []
        self._arm_v = [plant.GetJointByName(j).velocity_start() for j in ARM_JOINTS] if self.has_arm else []
        if self.has_base:
            planar = plant.GetJointByName(PLANAR_JOINT)
            self._base_q, self._base_v = planar.position_start(), planar.velocity_start()
        self._actuators = [plant.GetJointActuatorByName(f"{j}_motor") for j in ARM_JOINTS] if self.has_arm else []
        self._dist_model = model_and_tree(scenario.model, scenario.params)[0]
        self.set_initial()

    def set_initial(self) -> None:
        """Positions and velocities from the scenario's initial block."""
        init = self.scenario.initial
        q = np.zeros(self.plant.num_positions())
        v = np.zeros(self.plant.num_velocities())
        if self.has_base:
            q[self._base_q:self._base_q + 3], v[self._base_v:self._base_v + 3] = initial_planar_pose(init)
        for i, axis in enumerate(ARM_JOINTS if self.has_arm else ()):
            q[self._arm_q[i]] = init.positions.get(axis, 0.0)
            v[self._arm_v[i]] = init.velocities.get(axis, 0.0)
        self.plant.SetPositions(self.context, q)
        self.plant.SetVelocities(self.context, v)

    def _q(self) -> np.ndarray:
        return self.plant.GetPositions(self.context)

    def _v(self) -> np.ndarray:
        return self.plant.GetVelocities(self.context)

    def heading(self) -> float:
        return float(self._q()[self._base_q + 2]) if self.has_base else 0.0

    def xy(self) -> np.ndarray:
        return self._q()[self._base_q:self._base_q + 2].copy()

    def arm_positions(self) -> np.ndarray:
        return self._q()[self._arm_q]

    def velocities(self) -> np.ndarray:
        v = self._v()
        arm = v[self._arm_v] if self.has_arm else np.zeros(0)
        if not self.has_base:
            return arm.copy()
        phi = self.heading()
        vx, vy, w = v[self._base_v:self._base_v + 3]
        return np.concatenate(([vx * np.cos(phi) + vy * np.sin(phi), w], arm))

    def side_speed(self) -> float:
        vx, vy = self._v()[self._base_v:self._base_v + 2]
        phi = self.heading()
        return float(-vx * np.sin(phi) + vy * np.cos(phi))

    def hold(self, u: np.ndarray, active: list[DisturbanceSpec]) -> None:
        plant, ctx, dk = self.plant, self.context, self.dk
        generalized = np.zeros(plant.num_velocities())
        if self.has_base:
            b = self.params.base
            tau_r, tau_l = u[0], u[1]
            force = tau_r / (2.0 * b.wheel_radius_right) + tau_l / (2.0 * b.wheel_radius_left)
            torque = b.track / (2.0 * b.wheel_radius_right) * tau_r - b.track / (2.0 * b.wheel_radius_left) * tau_l
            self._along_heading(generalized, force, torque)
        if self.has_arm:
            act = np.zeros(plant.num_actuators())
            for i, a in enumerate(self._actuators):
                act[a.input_start()] = u[-3 + i]
            plant.get_actuation_input_port().FixValue(ctx, act)
        spatial = []
        for spec in active:
            if spec.kind == "axis":
                self._axis_force(generalized, str(spec.axis), spec.magnitude)
                continue
            body = plant.GetBodyByName(str(spec.body))
            point = body_com(self._dist_model, str(spec.body)) if spec.point == "com" else spec.point
            f = dk.ExternallyAppliedSpatialForce()
            f.body_index = body.index()
            f.p_BoBq_B = np.asarray(point, dtype=float)
            f.F_Bq_W = dk.SpatialForce(np.asarray(spec.torque, dtype=float), np.asarray(spec.force, dtype=float))
            spatial.append(f)
        plant.get_applied_generalized_force_input_port().FixValue(ctx, generalized)
        plant.get_applied_spatial_force_input_port().FixValue(ctx, spatial)

    def _along_heading(self, generalized: np.ndarray, force: float, torque: float) -> None:
        phi = self.heading()
        generalized[self._base_v] += force * np.cos(phi)
        generalized[self._base_v + 1] += force * np.sin(phi)
        generalized[self._base_v + 2] += torque

    def _axis_force(self, generalized: np.ndarray, axis: str, magnitude: float) -> None:
        if axis == "base_linear":
            self._along_heading(generalized, magnitude, 0.0)
        elif axis == "base_angular":
            self._along_heading(generalized, 0.0, magnitude)
        else:
            generalized[self._arm_v[ARM_JOINTS.index(axis)]] += magnitude

    def advance(self, t_next: float) -> None:
        self.simulator.AdvanceTo(t_next)


def multibody_plant(model: str, params: RobotParams) -> Any:
    """A finalized continuous-time MultibodyPlant of the exported URDF of ``model`` ("arm", "base",
    "mobile_manipulator"): the arm welded to the world, or the base on a damped planar joint."""
    dk = import_drake()
    plant = dk.MultibodyPlant(0.0)
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.ERROR)
    try:
        dk.Parser(plant).AddModelsFromString(export_urdf(params, model), "urdf")
    finally:
        drake_log.setLevel(level)
    world = plant.world_frame()
    if model != "arm":
        b = params.base
        damping = np.array([b.linear_friction, b.linear_friction, b.angular_friction])
        plant.AddJoint(dk.PlanarJoint(PLANAR_JOINT, world, plant.GetFrameByName("base_link"), damping))
    else:
        plant.WeldFrames(world, plant.GetFrameByName("arm_mount"))
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.gravity])
    plant.Finalize()
    return plant
